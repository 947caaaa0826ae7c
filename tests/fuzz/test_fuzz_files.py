"""The files users hand to the command line, fuzzed: only the documented one-line errors.

- ``contract replay`` input (``LoopClosureProposal.from_dict``, ``read_proposals``, the whole
  command): ``InvalidProposal`` / ``CliError`` naming the file and line, exit code 2.
- genesis files (``Genesis.from_dict``, ``load_genesis``): ``GenesisError`` naming the file;
  whatever loads can be hashed (its canonical encoding exists).
- key files (``load_key_file``): ``KeyFileError`` naming the file.
- scenario files (``scenario_from_dict``, ``load_scenario``): ``ScenarioError`` naming the file;
  whatever loads can seed a simulation.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fuzz_samples import FUZZ, GENESIS, PROPOSAL, json_bytes, json_values, mutated, mutated_json
from hypothesis import given
from hypothesis import strategies as st

from bftslam import cli
from bftslam.commands.contract import read_proposals
from bftslam.errors import CliError
from contracts import InvalidProposal, LoopClosureProposal
from node import crypto
from node.errors import GenesisError, KeyFileError
from node.genesis import Genesis, load_genesis
from node.keys import Keys
from node.ledger import Ledger
from simulator.errors import ScenarioError
from simulator.scenario import SCENARIOS_DIR, load_scenario, scenario_from_dict

THESIS_TOML = (SCENARIOS_DIR / "thesis.toml").read_bytes()
PROPOSAL_LINE = json.dumps(PROPOSAL.to_dict()).encode()
GENESIS_JSON = json.dumps(GENESIS.to_dict()).encode()
KEY_JSON = json.dumps(crypto.make_key_file(1, crypto.dev_key(1)).to_dict()).encode()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz-files")


def one_line(exc: BaseException, path: Path) -> None:
    text = str(exc)
    assert "\n" not in text and str(path) in text, text


# -- contract replay ----------------------------------------------------------------------------


@FUZZ
@given(value=json_values)
def test_proposal_from_any_json_raises_only_invalid_proposal(value: Any) -> None:
    for doc in (value, {**PROPOSAL.to_dict(), **value} if isinstance(value, dict) else value):
        with contextlib.suppress(InvalidProposal):
            assert isinstance(LoopClosureProposal.from_dict(doc), LoopClosureProposal)


@FUZZ
@given(data=st.data())
def test_replay_input_lines(workdir: Path, data: st.DataObject) -> None:
    lines = data.draw(
        st.lists(
            st.one_of(
                st.just(PROPOSAL_LINE),
                mutated_json(PROPOSAL_LINE),
                json_values.map(json_bytes),
                st.binary(max_size=80),
            ),
            min_size=1,
            max_size=4,
        )
    )
    path = workdir / "proposals.jsonl"
    path.write_bytes(b"\n".join(line.replace(b"\n", b" ") for line in lines) + b"\n")
    try:
        proposals = read_proposals(str(path))
    except CliError as exc:
        one_line(exc, path)
        return
    assert all(isinstance(p, LoopClosureProposal) for p in proposals)


@pytest.mark.parametrize(
    "content",
    [
        PROPOSAL_LINE + b"\n" + b"[" * 20_000 + b"]" * 20_000 + b"\n",
        PROPOSAL_LINE.replace(b'"sender": 1', b'"sender": ' + b"9" * 5000),
        PROPOSAL_LINE.replace(b"0.5", b"7" * 400, 1),
        PROPOSAL_LINE.replace(b"0.5", b"1e999", 1),
        b"\xff\xfe\x00garbage\n",
        b'{"scene": "s"}\n',
    ],
)
def test_replay_command_hostile_files(workdir: Path, content: bytes) -> None:
    path = workdir / "hostile.jsonl"
    path.write_bytes(content)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(["contract", "replay", str(path)])
    assert code == 2
    message = err.getvalue()
    assert message.count("\n") == 1 and str(path) in message, message


# -- genesis files --------------------------------------------------------------------------------


def _genesis_field_strategy() -> st.SearchStrategy[dict[str, Any]]:
    base = GENESIS.to_dict()

    def mutate(field_value: tuple[str, Any]) -> dict[str, Any]:
        field, value = field_value
        doc = json.loads(json.dumps(base))
        if field.startswith("contract_params."):
            doc["contract_params"][field.split(".", 1)[1]] = value
        else:
            doc[field] = value
        return doc

    fields = [*base, *(f"contract_params.{k}" for k in base["contract_params"])]
    values = st.one_of(
        json_values,
        st.sampled_from([2**32, 2**63, 2**64, -(2**63) - 1, 10**400, 1.5, -1, 0, 65536]),
    )
    return st.tuples(st.sampled_from(fields), values).map(mutate)


@FUZZ
@given(doc=st.one_of(json_values, _genesis_field_strategy()))
def test_genesis_from_any_json_raises_only_genesis_error(doc: Any) -> None:
    try:
        genesis = Genesis.from_dict(doc)
    except GenesisError as exc:
        assert "\n" not in str(exc)
        return
    assert len(genesis.genesis_hash) == 32  # whatever loads has a canonical encoding
    Ledger(genesis)  # and can start a node: a ledger and its key space
    Keys(genesis.swarm)


@FUZZ
@given(data=st.data())
def test_genesis_files(workdir: Path, data: st.DataObject) -> None:
    raw = data.draw(st.one_of(mutated(GENESIS_JSON), mutated_json(GENESIS_JSON), st.binary()))
    path = workdir / "genesis.json"
    path.write_bytes(raw)
    try:
        genesis = load_genesis(path)
    except GenesisError as exc:
        one_line(exc, path)
        return
    assert len(genesis.genesis_hash) == 32
    Keys(genesis.swarm)


# -- key files -----------------------------------------------------------------------------------


@FUZZ
@given(data=st.data())
def test_key_files(workdir: Path, data: st.DataObject) -> None:
    raw = data.draw(
        st.one_of(
            mutated(KEY_JSON),
            mutated_json(KEY_JSON),
            json_values.map(json_bytes),
            st.binary(max_size=200),
        )
    )
    path = workdir / "key.json"
    path.write_bytes(raw)
    try:
        key = crypto.load_key_file(path)
    except KeyFileError as exc:
        one_line(exc, path)
        return
    assert crypto.public_key(key.private_key) == key.public_key


# -- scenario files ------------------------------------------------------------------------------


def _toml_values() -> st.SearchStrategy[Any]:
    scalars = st.one_of(
        st.booleans(),
        st.integers(),
        st.sampled_from([10**400, -(10**400), 2**64, -1, 0]),
        st.floats(),
        st.text(max_size=20),
    )
    return st.recursive(
        scalars,
        lambda inner: st.one_of(
            st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=4)
        ),
        max_leaves=20,
    )


SCENARIO_KEYS = sorted(load_scenario("thesis").__dataclass_fields__)


@FUZZ
@given(
    changes=st.dictionaries(
        st.one_of(st.sampled_from(SCENARIO_KEYS), st.text(max_size=10)),
        _toml_values(),
        max_size=3,
    )
)
def test_scenario_from_any_values_raises_only_scenario_error(changes: dict[str, Any]) -> None:
    try:
        scenario = scenario_from_dict(changes, "fuzz.toml")
    except ScenarioError as exc:
        assert "\n" not in str(exc) and "fuzz.toml" in str(exc)
        return
    np.random.SeedSequence(scenario.seed)  # whatever loads can seed a simulation


@FUZZ
@given(data=st.data())
def test_scenario_files(workdir: Path, data: st.DataObject) -> None:
    raw = data.draw(
        st.one_of(
            mutated(THESIS_TOML),
            st.binary(max_size=200),
            st.sampled_from(
                [
                    b"dt = " + b"1" * 5000,
                    b"dt = " + b"1" * 400,
                    b"seed = -1",
                    b"a = " + b"[" * 5000 + b"]" * 5000,
                    b"n_robots = 99999999999999999999999",
                    b"\xff\xfe",
                ]
            ),
        )
    )
    path = workdir / "scenario.toml"
    path.write_bytes(raw)
    try:
        scenario = load_scenario(path)
    except ScenarioError as exc:
        one_line(exc, path)
        return
    np.random.SeedSequence(scenario.seed)
