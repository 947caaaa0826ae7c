"""CLI: keygen, genesis, ledger verify (through bftslam.cli.main)."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from node_scenarios import produce, tx

from bftslam import cli
from node import crypto
from node.genesis import load_genesis
from node.ledger import Ledger
from node.store import BlockStore


def test_keygen(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "k.json"
    assert cli.main(["keygen", "--robot", "7", "--out", str(out)]) == 0
    key = crypto.load_key_file(out)
    assert key.robot == 7 and not key.insecure_dev_key
    assert key.private_key != crypto.dev_key(7)
    assert cli.main(["keygen", "--robot", "7", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_genesis_from_key_files(tmp_path: Path) -> None:
    keys = []
    for r in (3, 1):
        path = tmp_path / f"{r}.json"
        assert cli.main(["keygen", "--robot", str(r), "--out", str(path)]) == 0
        keys.append(str(path))
    sim = tmp_path / "sim.json"
    assert cli.main(["keygen", "--simulator", "--out", str(sim)]) == 0
    assert sim.stat().st_mode & 0o777 == 0o600
    out = tmp_path / "g.json"
    args = ["genesis", "--out", str(out), "--keys", *keys, "--swarm", "lab", "--stake", "3"]
    assert cli.main(args) == 2  # nodes could not authenticate their sensors
    assert cli.main([*args, "--simulator-key", str(sim)]) == 0
    g = load_genesis(out)
    assert g.authority_ids == (1, 3) and g.swarm == "lab" and g.contract_params.stake == 3
    assert g.simulator_key == crypto.public_key(crypto.load_simulator_key_file(sim))


def test_genesis_dev_robots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, kd = tmp_path / "g.json", tmp_path / "keys"
    argv = ["genesis", "--out", str(out), "--robots", "5", "--keys-dir", str(kd)]
    assert cli.main([*argv, "--signer-limit", "2", "--block-period", "1.5"]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "INSECURE" in err
    g = load_genesis(out)
    assert g.n == 5 and g.signer_limit == 2 and g.block_period_s == 1.5
    key = crypto.load_key_file(kd / "robot-4.json")
    assert key.insecure_dev_key and key.private_key == crypto.dev_key(4)
    assert crypto.load_simulator_key_file(kd / "simulator.json") == crypto.dev_simulator_key()
    assert g.simulator_key == crypto.public_key(crypto.dev_simulator_key())


def test_genesis_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "g.json")
    assert cli.main(["genesis", "--out", out, "--keys", str(tmp_path / "none.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert "none.json" in err and "\n" not in err
    assert cli.main(["genesis", "--out", out, "--robots", "3", "--signer-limit", "9"]) == 2
    assert "signer_limit" in capsys.readouterr().err


def _node_db(tmp_path: Path) -> tuple[Path, Path, Ledger]:
    gpath = tmp_path / "g.json"
    assert cli.main(["genesis", "--out", str(gpath), "--robots", "4"]) == 0
    g = load_genesis(gpath)
    ledger = Ledger(g)
    db = tmp_path / "node.db"
    with BlockStore(db, g) as store:
        for h in range(1, 6):
            store.put_block(produce(ledger, txs=[tx(g, h % 4, (h - 1) // 4)]))
    return gpath, db, ledger


def test_ledger_verify_ok(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gpath, db, ledger = _node_db(tmp_path)
    capsys.readouterr()
    assert cli.main(["ledger", "verify", str(db), "--genesis", str(gpath)]) == 0
    line = capsys.readouterr().out.strip()
    assert line == (
        f"ok: 6 blocks, head 5 {ledger.head.hash.hex()[:8]}, "
        f"state root {ledger.state.state_root().hex()[:8]}"
    )


def test_ledger_verify_tampered_state_root(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A row rewritten consistently (checksum and hash fixed) still fails re-execution."""
    gpath, db, ledger = _node_db(tmp_path)
    g = load_genesis(gpath)
    import dataclasses

    from node.block import Block

    block = ledger.canonical_block(3)
    assert block is not None
    header = dataclasses.replace(block.header, state_root=bytes(32), signature=bytes(64))
    signer = header.signer
    evil = Block(header.signed(crypto.dev_key(signer)), block.transactions)
    con = sqlite3.connect(db)
    con.execute(
        "UPDATE blocks SET hash = ?, data = ?, checksum = ? WHERE hash = ?",
        (evil.hash, evil.encode(), crypto.sha256(evil.encode()), block.hash),
    )
    con.commit()
    con.close()
    assert g.n == 4
    capsys.readouterr()
    assert cli.main(["ledger", "verify", str(db), "--genesis", str(gpath)]) == 1
    out = capsys.readouterr().out.strip()
    assert out.startswith("fault:") and "height 3" in out and "bad_state_root" in out


def test_ledger_verify_flipped_bytes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gpath, db, ledger = _node_db(tmp_path)
    block = ledger.canonical_block(2)
    assert block is not None
    raw = bytearray(db.read_bytes())
    pos = raw.find(block.header.signature)
    raw[pos] ^= 0x01
    db.write_bytes(bytes(raw))
    capsys.readouterr()
    assert cli.main(["ledger", "verify", str(db), "--genesis", str(gpath)]) == 1
    out = capsys.readouterr().out
    assert "fault" in out and "height 2" in out


def test_ledger_verify_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gpath, db, _ = _node_db(tmp_path)
    assert cli.main(["ledger", "verify", str(tmp_path / "x.db"), "--genesis", str(gpath)]) == 2
    bad_g = tmp_path / "bad.json"
    bad_g.write_text(json.dumps({"swarm": "x"}))
    assert cli.main(["ledger", "verify", str(db), "--genesis", str(bad_g)]) == 2
    other = tmp_path / "other.json"
    assert cli.main(["genesis", "--out", str(other), "--robots", "3"]) == 0
    assert cli.main(["ledger", "verify", str(db), "--genesis", str(other)]) == 2
    assert "belongs to genesis" in capsys.readouterr().err
