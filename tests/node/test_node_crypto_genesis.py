"""Ed25519 helpers, key files, genesis JSON and hash, pure consensus rules."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from node_scenarios import genesis4, seed

from contracts import ContractParams
from node import consensus, crypto
from node.errors import GenesisError, KeyFileError
from node.genesis import Genesis, load_genesis, make_dev_genesis, save_genesis


def test_sign_verify_and_forgery() -> None:
    msg = b"hello swarm"
    sig = crypto.sign(seed(1), msg)
    pub = crypto.public_key(seed(1))
    assert len(sig) == 64 and crypto.verify(pub, msg, sig)
    assert not crypto.verify(pub, msg + b"!", sig)
    assert not crypto.verify(crypto.public_key(seed(2)), msg, sig)
    forged = bytes([sig[0] ^ 1]) + sig[1:]
    assert not crypto.verify(pub, msg, forged)
    assert not crypto.verify(pub, msg, sig[:10])
    assert not crypto.verify(b"\x00" * 31, msg, sig)
    assert not crypto.verify(b"\xff" * 32, msg, sig)  # not a curve point: no exception
    assert crypto.VerifyKey(pub).verify(msg, sig)
    assert crypto.SigningKey(seed(1)).sign(msg) == sig


def test_dev_key_is_deterministic_and_named() -> None:
    assert crypto.dev_key(3) == crypto.sha256(b"bftslam-dev-key-INSECURE:3")
    assert crypto.dev_key(3) != crypto.dev_key(4)


def test_key_file_round_trip_and_errors(tmp_path: Path) -> None:
    path = tmp_path / "k.json"
    key = crypto.make_key_file(5, crypto.dev_key(5), insecure_dev_key=True)
    crypto.save_key_file(path, key)
    assert crypto.load_key_file(path) == key
    with pytest.raises(KeyFileError, match="cannot read"):
        crypto.load_key_file(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    with pytest.raises(KeyFileError, match=r"bad\.json: not valid JSON"):
        crypto.load_key_file(bad)
    data = key.to_dict()
    data["public_key"] = crypto.public_key(crypto.dev_key(6)).hex()
    bad.write_text(json.dumps(data))
    with pytest.raises(KeyFileError, match="does not match"):
        crypto.load_key_file(bad)


def test_genesis_defaults_and_hash() -> None:
    g = genesis4()
    assert g.signer_limit == 3 and make_dev_genesis(1).signer_limit == 1
    assert make_dev_genesis(8).signer_limit == 5
    assert g.authority_ids == (0, 1, 2, 3)
    assert g.genesis_hash == genesis4().genesis_hash
    assert g.genesis_hash != genesis4(block_period_s=4.0).genesis_hash
    assert g.genesis_hash != genesis4(contract_params=ContractParams(stake=2)).genesis_hash
    shuffled = Genesis("test", tuple(reversed(g.authorities)), simulator_key=g.simulator_key)
    assert shuffled.authorities == g.authorities and shuffled.genesis_hash == g.genesis_hash


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"signer_limit": 5}, "signer_limit"),
        ({"block_period_s": 0.0}, "block_period_s"),
        ({"swarm": ""}, "swarm"),
        ({"authorities": ()}, "authorities"),
    ],
)
def test_genesis_validation(changes: dict, match: str) -> None:
    base = {"swarm": "x", "authorities": genesis4().authorities}
    with pytest.raises(GenesisError, match=match):
        Genesis(**{**base, **changes})


def test_genesis_json_round_trip_and_errors(tmp_path: Path) -> None:
    g = genesis4(block_period_s=2.5, contract_params=ContractParams(security_threshold=2))
    path = tmp_path / "g.json"
    save_genesis(path, g)
    assert load_genesis(path) == g and load_genesis(path).genesis_hash == g.genesis_hash
    data = json.loads(path.read_text())
    data["bogus"] = 1
    path.write_text(json.dumps(data))
    with pytest.raises(GenesisError, match=r"g\.json: unknown field"):
        load_genesis(path)
    del data["bogus"]
    data["contract_params"]["stake"] = -1
    path.write_text(json.dumps(data))
    with pytest.raises(GenesisError, match="contract_params"):
        load_genesis(path)
    with pytest.raises(GenesisError, match="cannot read"):
        load_genesis(tmp_path / "none.json")


def test_consensus_rules() -> None:
    g = genesis4()
    assert [consensus.inturn_signer(g, h) for h in range(5)] == [0, 1, 2, 3, 0]
    assert consensus.expected_difficulty(g, 5, 1) == 2
    assert consensus.expected_difficulty(g, 5, 2) == 1
    assert consensus.signer_allowed(g, (0, 1, 2), 0)
    assert not consensus.signer_allowed(g, (0, 1, 2), 1)
    assert consensus.signer_allowed(genesis4(signer_limit=1), (1,), 1)
    assert consensus.earliest_timestamp_ms(g, 1000, 5, 1) == 6000
    assert consensus.earliest_timestamp_ms(g, 1000, 5, 0) == 6000 + 3 * 1000
    assert consensus.timestamp_valid(g, 0, 5000, 5000 - g.max_future_drift_ms)
    assert not consensus.timestamp_valid(g, 0, 4999, 10**9)
    assert not consensus.timestamp_valid(g, 0, 9000, 9000 - g.max_future_drift_ms - 1)
    heavy = consensus.fork_choice_key(5, b"\xff" * 32)
    light = consensus.fork_choice_key(4, b"\x00" * 32)
    assert heavy > light
    assert consensus.fork_choice_key(4, b"\x01" * 32) > consensus.fork_choice_key(4, b"\x02" * 32)


@pytest.mark.parametrize(
    "field", [{"genesis_time": 2.0**64}, {"block_period_s": 1e300}, {"max_future_drift_s": 1e19}]
)
def test_genesis_times_fit_the_wire(field: dict[str, float]) -> None:
    """A genesis time beyond u64 milliseconds passed validation and ``Ledger(genesis)`` then
    raised ``struct.error`` (fuzzed)."""
    with pytest.raises(GenesisError, match="must be a number in"):
        make_dev_genesis(4, **field)  # type: ignore[arg-type]
