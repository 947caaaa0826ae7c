"""SQLite persistence of a node's blocks and mempool (stdlib ``sqlite3``, WAL, synchronous=FULL).

Schema (version 2)::

    meta(key TEXT PRIMARY KEY, value BLOB)        schema_version, genesis_hash
    blocks(hash BLOB PRIMARY KEY, height INTEGER, parent BLOB, data BLOB, checksum BLOB)
    mempool(tx_id BLOB PRIMARY KEY, data BLOB, checksum BLOB)
    chunks(owner INTEGER, first_keyframe INTEGER, data BLOB, checksum BLOB)   signed pose-graph
        chunks the node holds (its own and verified ones of others), PRIMARY KEY (owner, first)
    odometry(keyframe INTEGER PRIMARY KEY, data BLOB)   the node's own keyframes not yet in a
        chunk: 12 big-endian f64 (odometry x, y, theta; covariance row-major)

Version 1 stores (no pose-graph tables) are upgraded in place when opened.

``checksum = sha256(data)``. ``put_block`` commits before returning: a block acknowledged is
durable. The store never trusts its content: ``load_ledger`` re-imports every stored block into
a fresh ``Ledger`` (signatures, state roots, everything re-checked). A checksum mismatch, an
undecodable row, an invalid block, or SQLite reporting a malformed file raises
``StoreCorrupted`` naming the file; it is never silently used.

An existing *empty* file is treated as a new store (SQLite creates files lazily, so a node
killed while creating its store leaves one); any other file without our schema is corrupted.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from contracts.se2 import Matrix3, Pose2
from node import crypto
from node.block import Block
from node.errors import DecodeError, StoreCorrupted, StoreError
from node.genesis import Genesis
from node.ledger import Ledger
from node.transaction import Transaction

SCHEMA_VERSION = 2
_POSE_GRAPH_SCHEMA = """
CREATE TABLE IF NOT EXISTS chunks (
    owner INTEGER NOT NULL, first_keyframe INTEGER NOT NULL,
    data BLOB NOT NULL, checksum BLOB NOT NULL, PRIMARY KEY (owner, first_keyframe)
);
CREATE TABLE IF NOT EXISTS odometry (keyframe INTEGER PRIMARY KEY, data BLOB NOT NULL);
"""
_ODOMETRY = struct.Struct(">12d")
FAR_FUTURE_MS = 2**63 - 1
"""``now_ms`` used when re-importing stored blocks: they were acknowledged earlier."""

_SCHEMA = (
    """
CREATE TABLE meta (key TEXT PRIMARY KEY, value BLOB NOT NULL);
CREATE TABLE blocks (
    hash BLOB PRIMARY KEY, height INTEGER NOT NULL, parent BLOB NOT NULL,
    data BLOB NOT NULL, checksum BLOB NOT NULL
);
CREATE INDEX blocks_height ON blocks(height);
CREATE TABLE mempool (tx_id BLOB PRIMARY KEY, data BLOB NOT NULL, checksum BLOB NOT NULL);
"""
    + _POSE_GRAPH_SCHEMA
)


@dataclass(frozen=True)
class StoredBlock:
    """A decoded, checksum-verified row of ``blocks``."""

    height: int
    block: Block


@dataclass(frozen=True)
class Fault:
    """First fault found by ``BlockStore.verify``."""

    height: int
    reason: str
    detail: str = ""


@dataclass(frozen=True)
class Verdict:
    """Result of ``BlockStore.verify``: the rebuilt ledger and the first fault, if any."""

    ledger: Ledger
    blocks: int
    fault: Fault | None


def _is_corruption(exc: sqlite3.Error) -> bool:
    text = str(exc).lower()
    return any(
        s in text for s in ("malformed", "not a database", "corrupt", "disk i/o", "no such table")
    )


class BlockStore:
    """The SQLite store of one node; use as a context manager or call ``close()``."""

    def __init__(self, path: str | Path, genesis: Genesis) -> None:
        self.path = Path(path)
        self.genesis = genesis
        existed = self.path.exists() and self.path.stat().st_size > 0
        if not self.path.parent.is_dir():
            raise StoreError(f"{self.path}: directory {self.path.parent} does not exist")
        try:
            self._db = sqlite3.connect(str(self.path), isolation_level=None)
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: cannot open: {exc}") from exc
        try:
            self._open(existed)
        except sqlite3.Error as exc:
            self._db.close()
            if _is_corruption(exc):
                raise StoreCorrupted(f"{self.path}: corrupted store: {exc}") from exc
            raise StoreError(f"{self.path}: cannot open: {exc}") from exc
        except StoreError:
            self._db.close()
            raise

    def _open(self, existed: bool) -> None:
        db = self._db
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not tables:
            if existed:
                raise StoreCorrupted(f"{self.path}: not a bftslam store (no tables)")
            db.executescript(
                "BEGIN IMMEDIATE;"
                + _SCHEMA
                + f"INSERT INTO meta VALUES ('schema_version', {SCHEMA_VERSION}),"
                + f" ('genesis_hash', X'{self.genesis.genesis_hash.hex()}');"
                + "COMMIT;"
            )
            return
        check = db.execute("PRAGMA quick_check").fetchone()
        if check is None or check[0] != "ok":
            raise StoreCorrupted(f"{self.path}: corrupted store: integrity check failed")
        if not {"meta", "blocks", "mempool"} <= tables:
            raise StoreCorrupted(f"{self.path}: missing tables")
        meta = dict(db.execute("SELECT key, value FROM meta").fetchall())
        if meta.get("schema_version") == 1:
            db.executescript(
                "BEGIN IMMEDIATE;"
                + _POSE_GRAPH_SCHEMA
                + f"UPDATE meta SET value = {SCHEMA_VERSION} WHERE key = 'schema_version';"
                + "COMMIT;"
            )
            meta["schema_version"] = SCHEMA_VERSION
        if meta.get("schema_version") != SCHEMA_VERSION:
            raise StoreError(
                f"{self.path}: schema version {meta.get('schema_version')!r}, "
                f"expected {SCHEMA_VERSION}"
            )
        stored = meta.get("genesis_hash")
        if stored != self.genesis.genesis_hash:
            shown = stored.hex()[:16] if isinstance(stored, bytes) else repr(stored)
            raise StoreError(
                f"{self.path}: belongs to genesis {shown}, "
                f"not {self.genesis.genesis_hash.hex()[:16]}"
            )

    # -- context -------------------------------------------------------------------------------

    def close(self) -> None:
        """Close the database."""
        self._db.close()

    def __enter__(self) -> BlockStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _execute(self, sql: str, params: tuple[object, ...] = ()) -> sqlite3.Cursor:
        try:
            return self._db.execute(sql, params)
        except sqlite3.Error as exc:
            if _is_corruption(exc):
                raise StoreCorrupted(f"{self.path}: corrupted store: {exc}") from exc
            raise StoreError(f"{self.path}: {exc}") from exc

    # -- blocks --------------------------------------------------------------------------------

    def put_block(self, block: Block) -> None:
        """Store ``block`` (idempotent); committed and synced before returning."""
        data = block.encode()
        self._execute(
            "INSERT OR IGNORE INTO blocks VALUES (?, ?, ?, ?, ?)",
            (block.hash, block.height, block.header.parent_hash, data, crypto.sha256(data)),
        )

    def has_block(self, block_hash: bytes) -> bool:
        """True when the store holds ``block_hash``."""
        row = self._execute("SELECT 1 FROM blocks WHERE hash = ?", (block_hash,)).fetchone()
        return row is not None

    def block_count(self) -> int:
        """Number of stored blocks (the genesis block is not stored)."""
        return int(self._execute("SELECT COUNT(*) FROM blocks").fetchone()[0])

    def iter_blocks(self) -> Iterator[StoredBlock]:
        """Every stored block by ascending height (then hash), checksums and hashes verified."""
        g = self.genesis
        rows = self._execute(
            "SELECT hash, height, data, checksum FROM blocks ORDER BY height, hash"
        ).fetchall()
        for block_hash, height, data, checksum in rows:
            where = f"{self.path}: block at height {height}"
            if not isinstance(data, bytes) or crypto.sha256(data) != checksum:
                raise StoreCorrupted(f"{where}: checksum mismatch")
            try:
                block = Block.decode(data, g.max_block_bytes, g.max_block_txs, g.max_tx_bytes)
            except DecodeError as exc:
                raise StoreCorrupted(f"{where}: undecodable: {exc}") from exc
            if block.hash != block_hash or block.height != height:
                raise StoreCorrupted(f"{where}: hash or height does not match the row")
            yield StoredBlock(height, block)

    # -- mempool -------------------------------------------------------------------------------

    def save_mempool(self, txs: tuple[Transaction, ...] | list[Transaction]) -> None:
        """Replace the stored mempool with ``txs`` (one transaction)."""
        db = self._db
        try:
            db.execute("BEGIN IMMEDIATE")
            db.execute("DELETE FROM mempool")
            db.executemany(
                "INSERT OR IGNORE INTO mempool VALUES (?, ?, ?)",
                [(tx.tx_id, tx.encode(), crypto.sha256(tx.encode())) for tx in txs],
            )
            db.execute("COMMIT")
        except sqlite3.Error as exc:
            if db.in_transaction:
                db.execute("ROLLBACK")
            if _is_corruption(exc):
                raise StoreCorrupted(f"{self.path}: corrupted store: {exc}") from exc
            raise StoreError(f"{self.path}: {exc}") from exc

    # -- pose graph ----------------------------------------------------------------------------

    def put_chunk(self, owner: int, first_keyframe: int, data: bytes) -> None:
        """Store a signed pose-graph chunk (idempotent); committed before returning."""
        db = self._db
        try:
            db.execute("BEGIN IMMEDIATE")
            db.execute(
                "INSERT OR IGNORE INTO chunks VALUES (?, ?, ?, ?)",
                (owner, first_keyframe, data, crypto.sha256(data)),
            )
            db.execute("COMMIT")
        except sqlite3.Error as exc:
            if db.in_transaction:
                db.execute("ROLLBACK")
            if _is_corruption(exc):
                raise StoreCorrupted(f"{self.path}: corrupted store: {exc}") from exc
            raise StoreError(f"{self.path}: {exc}") from exc

    def load_chunks(self) -> list[bytes]:
        """Stored chunks (checksum-verified bytes), by owner and first keyframe."""
        out = []
        for data, checksum in self._execute(
            "SELECT data, checksum FROM chunks ORDER BY owner, first_keyframe"
        ).fetchall():
            if not isinstance(data, bytes) or crypto.sha256(data) != checksum:
                raise StoreCorrupted(f"{self.path}: pose-graph chunk checksum mismatch")
            out.append(data)
        return out

    def put_odometry(
        self, keyframe: int, odometry: tuple[float, ...], covariance: tuple[float, ...]
    ) -> None:
        """Store one of the node's own keyframes as it arrives; committed before returning."""
        self._execute(
            "INSERT OR REPLACE INTO odometry VALUES (?, ?)",
            (keyframe, _ODOMETRY.pack(*odometry, *covariance)),
        )

    def load_odometry(self) -> dict[int, tuple[Pose2, Matrix3]]:
        """The node's own stored keyframes: ``keyframe -> (odometry, covariance)``."""
        out: dict[int, tuple[Pose2, Matrix3]] = {}
        for keyframe, data in self._execute("SELECT keyframe, data FROM odometry").fetchall():
            if not isinstance(data, bytes) or len(data) != _ODOMETRY.size:
                raise StoreCorrupted(f"{self.path}: malformed odometry row {keyframe}")
            values = _ODOMETRY.unpack(data)
            v = values
            covariance = (v[3], v[4], v[5], v[6], v[7], v[8], v[9], v[10], v[11])
            out[int(keyframe)] = ((v[0], v[1], v[2]), covariance)
        return out

    def load_mempool(self) -> list[Transaction]:
        """Stored mempool transactions, by tx id."""
        out = []
        for tx_id, data, checksum in self._execute(
            "SELECT tx_id, data, checksum FROM mempool ORDER BY tx_id"
        ).fetchall():
            if not isinstance(data, bytes) or crypto.sha256(data) != checksum:
                raise StoreCorrupted(f"{self.path}: mempool checksum mismatch")
            try:
                tx = Transaction.decode(data, self.genesis.max_tx_bytes)
            except DecodeError as exc:
                raise StoreCorrupted(f"{self.path}: undecodable mempool row: {exc}") from exc
            if tx.tx_id != tx_id:
                raise StoreCorrupted(f"{self.path}: mempool id does not match")
            out.append(tx)
        return out

    # -- rebuild -------------------------------------------------------------------------------

    def verify(self) -> Verdict:
        """Re-import every stored block into a fresh ledger; stop at the first fault.

        Storage-level corruption (checksums, undecodable rows, SQLite errors) raises
        ``StoreCorrupted``; a well-stored block the ledger refuses is reported as the fault.
        """
        # Every stored block was acknowledged: no re-execution budget while rebuilding.
        ledger = Ledger(self.genesis, reexec_budget=FAR_FUTURE_MS)
        count = 0
        for stored in self.iter_blocks():
            res = ledger.import_block(stored.block, FAR_FUTURE_MS)
            if res.status == "orphan":
                return Verdict(ledger, count, Fault(stored.height, "missing_parent"))
            if res.reason == "equivocation_cap":
                # A third twin, stored because a block built on it: held, and connected when
                # that block comes (height order); without one it is an equivocator's side block.
                continue
            if not res.accepted:
                return Verdict(
                    ledger, count, Fault(stored.height, res.reason or res.status, res.detail)
                )
            count += 1 + sum(1 for c in res.connected if c.accepted)
        ledger.reexec_budget = 4 * ledger.checkpoint_interval  # the default, for live traffic
        return Verdict(ledger, count, None)

    def load_ledger(self, mempool: bool = True) -> Ledger:
        """Rebuild the ledger from disk (blocks re-validated, then, with ``mempool``, the stored
        mempool; a node admits that itself to see each transaction's verdict)."""
        verdict = self.verify()
        if verdict.fault is not None:
            f = verdict.fault
            raise StoreCorrupted(f"{self.path}: block at height {f.height} is invalid: {f.reason}")
        ledger = verdict.ledger
        if mempool:
            for tx in self.load_mempool():
                ledger.add_transaction(tx)
        return ledger
