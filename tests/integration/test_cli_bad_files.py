"""Broken genesis, key and scenario files and unusable data directories: exit code 2 and one
line on stderr naming the file and the problem, never a traceback.

Most cases go through ``bftslam.cli.main`` in-process (fast); the ``real_process`` cases run the
installed entry point as a subprocess, exactly as a user would.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from bftslam import cli
from node import crypto
from node.genesis import make_dev_genesis, save_genesis

Files = dict[str, Path]


@pytest.fixture
def files(tmp_path: Path) -> Files:
    """A valid 3-robot genesis, robot 0's key and a scenario, in ``tmp_path``."""
    genesis = tmp_path / "genesis.json"
    save_genesis(genesis, make_dev_genesis(3, swarm="bad"))
    key = tmp_path / "robot0.json"
    crypto.save_key_file(key, crypto.make_key_file(0, crypto.dev_key(0), insecure_dev_key=True))
    scenario = tmp_path / "scenario.toml"
    scenario.write_text('name = "ok"\nn_robots = 3\ninitial_poses = []\n')
    return {"genesis": genesis, "key": key, "scenario": scenario, "dir": tmp_path}


def run_cli(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str]:
    code = cli.main(argv)
    return code, capsys.readouterr().err


def assert_one_line(code: int, err: str, path: Path | str, *fragments: str) -> None:
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("bftslam: error: "), err
    assert str(path) in err, err
    for fragment in fragments:
        assert fragment in err, err


def node_argv(f: Files, **changes: str) -> list[str]:
    args = {
        "--id": "0",
        "--genesis": str(f["genesis"]),
        "--key": str(f["key"]),
        "--data": str(f["dir"] / "node0"),
        **changes,
    }
    return ["node", *[x for kv in args.items() for x in kv], "--connect", "tcp/127.0.0.1:9"]


GENESIS_BREAKAGES: dict[str, tuple[Callable[[dict], object], str]] = {
    "not_json": (lambda d: "{swarm", "not valid JSON"),
    "array": (lambda d: [d], "must be a JSON object"),
    "unknown_field": (lambda d: {**d, "bogus\nfield": 1}, "unknown field"),
    "missing_authorities": (lambda d: {"swarm": "bad"}, "missing field: authorities"),
    "swarm_not_a_key": (lambda d: {**d, "swarm": "a/b"}, "swarm must be"),
    "bad_public_key": (
        lambda d: {**d, "authorities": [{"robot": 0, "public_key": "zz"}]},
        "public_key must be hex",
    ),
    "huge_threshold": (
        lambda d: {**d, "contract_params": {"security_threshold": 2**40}},
        "security_threshold",
    ),
    "fractional_stake": (lambda d: {**d, "contract_params": {"stake": 1.5}}, "stake"),
    "params_not_object": (lambda d: {**d, "contract_params": [1]}, "contract_params"),
    "huge_period": (lambda d: {**d, "block_period_s": 10**400}, "block_period_s"),
    "signer_limit": (lambda d: {**d, "signer_limit": 9}, "signer_limit"),
}


@pytest.mark.parametrize("case", sorted(GENESIS_BREAKAGES))
def test_node_with_a_broken_genesis(
    files: Files, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    breakage, fragment = GENESIS_BREAKAGES[case]
    data = breakage(json.loads(files["genesis"].read_text()))
    files["genesis"].write_text(data if isinstance(data, str) else json.dumps(data))
    code, err = run_cli(capsys, node_argv(files))
    assert_one_line(code, err, files["genesis"], fragment)
    assert not (files["dir"] / "node0").exists(), "nothing is created for a bad genesis"


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (b"[" * 50_000 + b"]" * 50_000, "not valid JSON"),
        (b'{"swarm": ' + b"1" * 5000 + b"}", "not valid JSON"),
        (b"\xff\xfe\x00", "not UTF-8"),
    ],
)
def test_hostile_genesis_bytes(
    files: Files, capsys: pytest.CaptureFixture[str], content: bytes, fragment: str
) -> None:
    files["genesis"].write_bytes(content)
    for argv in (
        node_argv(files),
        ["ledger", "verify", str(files["dir"] / "x.db"), "--genesis", str(files["genesis"])],
    ):
        code, err = run_cli(capsys, argv)
        assert_one_line(code, err, files["genesis"], fragment)


def test_missing_genesis_and_a_directory(files: Files, capsys: pytest.CaptureFixture[str]) -> None:
    for path in (files["dir"] / "none.json", files["dir"]):
        code, err = run_cli(capsys, node_argv(files, **{"--genesis": str(path)}))
        assert_one_line(code, err, path, "cannot read")


KEY_BREAKAGES: dict[str, tuple[bytes | Callable[[dict], object], str]] = {
    "not_json": (b"{", "not valid JSON"),
    "not_utf8": (b"\xff\xfe", "not valid JSON"),
    "deep": (b"[" * 50_000 + b"]" * 50_000, "not valid JSON"),
    "huge_number": (b'{"robot": ' + b"9" * 5000 + b"}", "not valid JSON"),
    "array": (lambda d: [d], "must be a JSON object"),
    "no_private_key": (lambda d: {k: v for k, v in d.items() if k != "private_key"}, "missing"),
    "bad_hex": (lambda d: {**d, "private_key": "xyz"}, "hex"),
    "short_key": (lambda d: {**d, "private_key": "00" * 16}, "32 bytes"),
    "mismatch": (lambda d: {**d, "public_key": "00" * 32}, "does not match"),
    "robot_type": (lambda d: {**d, "robot": "0"}, "'robot' must be an integer"),
    "other_robot": (lambda d: {**d, "robot": 1}, "not of robot 0"),
}


@pytest.mark.parametrize("case", sorted(KEY_BREAKAGES))
def test_node_with_a_broken_key_file(
    files: Files, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    breakage, fragment = KEY_BREAKAGES[case]
    if isinstance(breakage, bytes):
        files["key"].write_bytes(breakage)
    else:
        files["key"].write_text(json.dumps(breakage(json.loads(files["key"].read_text()))))
    code, err = run_cli(capsys, node_argv(files))
    assert_one_line(code, err, files["key"], fragment)


def test_genesis_command_with_a_broken_key_file(
    files: Files, capsys: pytest.CaptureFixture[str]
) -> None:
    files["key"].write_bytes(b'{"robot": ' + b"[" * 30_000)
    out = files["dir"] / "g2.json"
    code, err = run_cli(capsys, ["genesis", "--out", str(out), "--keys", str(files["key"])])
    assert_one_line(code, err, files["key"], "not valid JSON")


def _unwritable_dir(tmp_path: Path) -> Path:
    if os.geteuid() != 0:
        path = tmp_path / "readonly"
        path.mkdir()
        path.chmod(0o500)
        return path
    for candidate in (Path("/proc/1"), Path("/proc/sys")):  # root writes anywhere else
        if candidate.is_dir() and not os.access(candidate, os.W_OK):
            return candidate
    pytest.skip("no unwritable directory available to root")


def test_node_with_unusable_data_directories(
    files: Files, capsys: pytest.CaptureFixture[str]
) -> None:
    tmp = files["dir"]
    (tmp / "a_file").write_text("x")
    (tmp / "dir_db" / "ledger.sqlite").mkdir(parents=True)
    (tmp / "junk_db").mkdir()
    (tmp / "junk_db" / "ledger.sqlite").write_bytes(b"this is not sqlite" * 100)
    other = tmp / "other_db"
    other.mkdir()
    from node.store import BlockStore

    BlockStore(other / "ledger.sqlite", make_dev_genesis(4, swarm="other")).close()
    cases = [
        (tmp / "a_file", tmp / "a_file", "cannot create data directory"),
        (tmp / "a_file" / "sub", tmp / "a_file" / "sub", "cannot create data directory"),
        (tmp / "dir_db", tmp / "dir_db" / "ledger.sqlite", "cannot open"),
        (tmp / "junk_db", tmp / "junk_db" / "ledger.sqlite", "corrupted store"),
        (other, other / "ledger.sqlite", "belongs to genesis"),
        (_unwritable_dir(tmp),) * 2 + ("not writable",),
    ]
    for data, named, fragment in cases:
        code, err = run_cli(capsys, node_argv(files, **{"--data": str(data)}))
        assert_one_line(code, err, named, fragment)


SCENARIO_BREAKAGES = {
    "unknown_key": ("n_robot = 3\n", "unknown key 'n_robot'"),
    "bad_toml": ("dt = = 1\n", "invalid TOML"),
    "huge_int": ("dt = " + "1" * 5000 + "\n", "invalid TOML"),
    "huge_float": ("dt = " + "1" * 400 + "\n", "key 'dt' must be finite"),
    "deep": ("a = " + "[" * 5000 + "]" * 5000 + "\n", "invalid TOML"),
    "negative_seed": ("seed = -1\n", "seed must be >= 0"),
    "poses": ("initial_poses = [[0, 0, 0]]\n", "initial_poses must hold n_robots"),
    "not_utf8": ("\udcff", "not UTF-8"),
}


@pytest.mark.parametrize("case", sorted(SCENARIO_BREAKAGES))
def test_simulate_and_swarm_with_a_broken_scenario(
    files: Files, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    text, fragment = SCENARIO_BREAKAGES[case]
    files["scenario"].write_bytes(text.encode("utf-8", "surrogateescape"))
    scenario = str(files["scenario"])
    code, err = run_cli(
        capsys, ["simulate", "--swarm", "bad", "--scenario", scenario, "--connect", "tcp/x:1"]
    )
    assert_one_line(code, err, scenario, fragment)
    out = files["dir"] / "swarm-out"
    code, err = run_cli(
        capsys,
        ["swarm", "--robots", "3", "--scenario", scenario, "--out", str(out), "--no-dashboard"],
    )
    assert_one_line(code, err, scenario, fragment)
    assert not out.exists(), "the swarm checks the scenario before starting anything"


def test_swarm_robot_counts_outside_3_to_64_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    for robots in ("2", "65"):
        code, err = run_cli(capsys, ["swarm", "--robots", robots, "--out", str(out)])
        assert_one_line(code, err, "--robots must be between 3 and 64")
    assert not out.exists()


def test_negative_seeds_are_refused(files: Files, capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (
        [*node_argv(files), "--seed", "-1"],
        ["simulate", "--swarm", "bad", "--seed", "-1", "--connect", "tcp/x:1"],
        ["swarm", "--seed", "-1", "--out", str(files["dir"] / "o"), "--no-dashboard"],
    ):
        code, err = run_cli(capsys, argv)
        assert code == 2 and err.count("\n") == 1 and "--seed must be >= 0" in err, err


@pytest.mark.integration
@pytest.mark.parametrize("what", ["genesis", "key", "data", "scenario"])
def test_real_process(files: Files, what: str) -> None:
    """The installed command behaves the same (exit code 2, one line naming the file)."""
    if what == "genesis":
        files["genesis"].write_text("[")
        argv, named = node_argv(files), files["genesis"]
    elif what == "key":
        files["key"].write_text('{"robot": 0}')
        argv, named = node_argv(files), files["key"]
    elif what == "data":
        (files["dir"] / "node0").write_text("a file, not a directory")
        argv, named = node_argv(files), files["dir"] / "node0"
    else:
        files["scenario"].write_text("comm_range = -1\n")
        argv = ["simulate", "--swarm", "bad", "--scenario", str(files["scenario"])]
        named = files["scenario"]
    proc = subprocess.run(
        [sys.executable, "-m", "bftslam", *argv], capture_output=True, text=True, timeout=60
    )
    assert_one_line(proc.returncode, proc.stderr, named)
    assert "Traceback" not in proc.stderr
