"""SQLite store: durability across reopen, corruption detection, mismatches."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from node_scenarios import FAR, genesis4, produce, tx

from node.errors import StoreCorrupted, StoreError
from node.ledger import Ledger
from node.store import BlockStore

G = genesis4()


def _filled(path: Path, n: int = 6) -> Ledger:
    ledger = Ledger(G)
    with BlockStore(path, G) as store:
        for h in range(1, n + 1):
            block = produce(ledger, txs=[tx(G, h % 4, (h - 1) // 4)])
            store.put_block(block)
        pending = tx(G, 0, 60)
        assert ledger.add_transaction(pending) == "accepted"
        store.save_mempool(ledger.mempool_transactions())
    return ledger


def test_reopen_gives_same_head_state_and_mempool(tmp_path: Path) -> None:
    db = tmp_path / "node.db"
    ledger = _filled(db)
    with BlockStore(db, G) as store:
        assert store.block_count() == 6
        again = store.load_ledger()
    assert again.head == ledger.head
    assert again.state.state_root() == ledger.state.state_root()
    assert again.mempool_transactions() == ledger.mempool_transactions()


def test_put_block_is_idempotent_and_side_blocks_survive(tmp_path: Path) -> None:
    db = tmp_path / "node.db"
    ledger = _filled(db, 2)
    side = produce(ledger, signer=0, import_it=False)
    other = produce(ledger, signer=3, import_it=False)
    with BlockStore(db, G) as store:
        store.put_block(side)
        store.put_block(side)
        store.put_block(other)
        assert store.has_block(side.hash)
        rebuilt = store.load_ledger()
    assert rebuilt.block(side.hash) is not None and rebuilt.block(other.hash) is not None
    assert rebuilt.head.hash == other.hash  # robot 3 is in turn at height 3


def test_genesis_mismatch(tmp_path: Path) -> None:
    db = tmp_path / "node.db"
    _filled(db, 1)
    with pytest.raises(StoreError, match="belongs to genesis") as info:
        BlockStore(db, genesis4(signer_limit=1))
    assert not isinstance(info.value, StoreCorrupted)
    assert str(db) in str(info.value)


def test_missing_directory(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="does not exist"):
        BlockStore(tmp_path / "nope" / "node.db", G)


def test_unwritable_location(tmp_path: Path) -> None:
    target = tmp_path / "dir.db"
    target.mkdir()  # a directory where the database file should be
    with pytest.raises(StoreError) as info:
        BlockStore(target, G)
    assert "\n" not in str(info.value) and str(target) in str(info.value)


def test_flipped_block_bytes_detected(tmp_path: Path) -> None:
    db = tmp_path / "node.db"
    ledger = _filled(db)
    block = ledger.canonical_block(3)
    assert block is not None
    raw = bytearray(db.read_bytes())
    pos = raw.find(block.header.signature)
    assert pos > 0
    raw[pos + 10] ^= 0xFF
    db.write_bytes(bytes(raw))
    with BlockStore(db, G) as store, pytest.raises(StoreCorrupted, match="height 3") as info:
        store.load_ledger()
    assert str(db) in str(info.value)


def test_flipped_file_header_detected(tmp_path: Path) -> None:
    db = tmp_path / "node.db"
    _filled(db)
    raw = bytearray(db.read_bytes())
    raw[0:16] = b"garbage garbage!"
    db.write_bytes(bytes(raw))
    with pytest.raises(StoreCorrupted) as info:
        BlockStore(db, G).load_ledger()
    assert str(db) in str(info.value)


@pytest.mark.parametrize("keep", [0.5, 0.9, 100])
def test_truncated_store_detected(tmp_path: Path, keep: float) -> None:
    db = tmp_path / "node.db"
    _filled(db, 40)
    raw = db.read_bytes()
    cut = int(len(raw) * keep) if keep < 1 else int(keep)
    db.write_bytes(raw[:cut])
    with pytest.raises(StoreCorrupted) as info:
        BlockStore(db, G).load_ledger()
    assert str(db) in str(info.value)


def test_tampered_row_with_valid_checksum_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "node.db"
    ledger = _filled(db)
    block = ledger.canonical_block(2)
    assert block is not None
    data = bytearray(block.encode())
    sig_at = data.find(block.header.signature)
    data[sig_at] ^= 1
    from node.crypto import sha256

    con = sqlite3.connect(db)
    con.execute(
        "UPDATE blocks SET data = ?, checksum = ? WHERE hash = ?",
        (bytes(data), sha256(bytes(data)), block.hash),
    )
    con.commit()
    con.close()
    with BlockStore(db, G) as store, pytest.raises(StoreCorrupted):  # hash != row's
        store.load_ledger()


def test_empty_file_is_a_new_store(tmp_path: Path) -> None:
    db = tmp_path / "node.db"
    db.write_bytes(b"")
    with BlockStore(db, G) as store:
        assert store.load_ledger().head.height == 0


def test_far_future_constant_used_in_rebuild() -> None:
    assert FAR < 2**63


def test_own_odometry_and_chunks_survive_reopening(tmp_path: Path) -> None:
    g = genesis4()
    path = tmp_path / "ledger.sqlite"
    cov = (0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001)
    with BlockStore(path, g) as store:
        store.put_odometry(1, (0.5, 0.0, 0.1), cov)
        store.put_odometry(2, (0.4, -0.1, 0.0), cov)
        store.put_chunk(0, 1, b"chunk bytes")
        store.put_chunk(0, 1, b"chunk bytes")  # idempotent
    with BlockStore(path, g) as store:
        assert store.load_odometry() == {1: ((0.5, 0.0, 0.1), cov), 2: ((0.4, -0.1, 0.0), cov)}
        assert store.load_chunks() == [b"chunk bytes"]


def test_a_version_1_store_is_upgraded_in_place(tmp_path: Path) -> None:
    g = genesis4()
    path = tmp_path / "ledger.sqlite"
    with BlockStore(path, g):
        pass
    db = sqlite3.connect(path)
    db.executescript(
        "DROP TABLE chunks; DROP TABLE odometry;"
        "UPDATE meta SET value = 1 WHERE key = 'schema_version';"
    )
    db.commit()
    db.close()
    with BlockStore(path, g) as store:
        assert store.load_odometry() == {} and store.load_chunks() == []
    db = sqlite3.connect(path)
    assert db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone() == (2,)
    db.close()
