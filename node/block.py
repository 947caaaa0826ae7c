"""Blocks, headers and the transactions Merkle root.

Header encoding (big-endian)::

    magic 0x48 "H" u8 | version u8 = 1 | chain_id 32 | height u64 | parent_hash 32 |
    timestamp_ms u64 | signer u16 | difficulty u8 | tx_root 32 | state_root 32 | signature 64

``signing_bytes()`` is everything but the signature; ``hash = sha256(full encoding)``.

Block encoding::

    magic 0x42 "B" u8 | version u8 = 1 | header bytes(u16) | tx count u32 | tx bytes(u32) ...

Merkle root over tx ids: leaf = sha256(0x00 || id), inner = sha256(0x01 || left || right), an
odd node at the end of a level is promoted unchanged; the empty root is sha256(b"").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

from node import crypto
from node.codec import Reader, Writer
from node.errors import DecodeError
from node.transaction import HASH_SIZE, Transaction

MAGIC_HEADER = 0x48
MAGIC_BLOCK = 0x42
BLOCK_VERSION = 1
HEADER_SIZE = 2 + 32 + 8 + 32 + 8 + 2 + 1 + 32 + 32 + 64
ZERO_HASH = bytes(32)
EMPTY_ROOT = crypto.sha256(b"")


def merkle_root(leaves: Sequence[bytes]) -> bytes:
    """Binary Merkle root (sha256, domain-separated leaf/inner, odd node promoted)."""
    if not leaves:
        return EMPTY_ROOT
    level = [crypto.sha256(b"\x00" + leaf) for leaf in leaves]
    while len(level) > 1:
        nxt = [
            crypto.sha256(b"\x01" + level[i] + level[i + 1]) for i in range(0, len(level) - 1, 2)
        ]
        if len(level) % 2:
            nxt.append(level[-1])
        level = nxt
    return level[0]


@dataclass(frozen=True)
class BlockHeader:
    """A block header; ``signature`` signs ``signing_bytes()``."""

    version: int
    chain_id: bytes
    height: int
    parent_hash: bytes
    timestamp_ms: int
    signer: int
    difficulty: int
    tx_root: bytes
    state_root: bytes
    signature: bytes = bytes(64)

    @cached_property
    def _signing_bytes(self) -> bytes:
        w = Writer().u8(MAGIC_HEADER).u8(self.version).fixed(self.chain_id, HASH_SIZE)
        w.u64(self.height).fixed(self.parent_hash, HASH_SIZE).u64(self.timestamp_ms)
        w.u16(self.signer).u8(self.difficulty)
        w.fixed(self.tx_root, HASH_SIZE).fixed(self.state_root, HASH_SIZE)
        return w.getvalue()

    def signing_bytes(self) -> bytes:
        """Encoding without the signature."""
        return self._signing_bytes

    @cached_property
    def _encoded(self) -> bytes:
        return self._signing_bytes + bytes(self.signature)

    def encode(self) -> bytes:
        """Full canonical encoding."""
        return self._encoded

    @cached_property
    def hash(self) -> bytes:
        """sha256 of the full encoding (signature included)."""
        return crypto.sha256(self._encoded)

    def signed(self, seed: bytes) -> BlockHeader:
        """A copy signed with ``seed``."""
        return BlockHeader(
            self.version,
            self.chain_id,
            self.height,
            self.parent_hash,
            self.timestamp_ms,
            self.signer,
            self.difficulty,
            self.tx_root,
            self.state_root,
            crypto.sign(seed, self.signing_bytes()),
        )

    @classmethod
    def decode(cls, data: bytes) -> BlockHeader:
        """Strict inverse of ``encode``; raises only ``DecodeError``."""
        r = Reader(data)
        version = r.header(MAGIC_HEADER, (BLOCK_VERSION,))
        header = cls(
            version=version,
            chain_id=r.fixed(HASH_SIZE),
            height=r.u64(),
            parent_hash=r.fixed(HASH_SIZE),
            timestamp_ms=r.u64(),
            signer=r.u16(),
            difficulty=r.u8(),
            tx_root=r.fixed(HASH_SIZE),
            state_root=r.fixed(HASH_SIZE),
            signature=r.fixed(crypto.SIGNATURE_SIZE),
        )
        r.finish()
        return header


@dataclass(frozen=True)
class Block:
    """A header and its ordered transactions."""

    header: BlockHeader
    transactions: tuple[Transaction, ...] = ()

    @property
    def hash(self) -> bytes:
        """The header hash."""
        return self.header.hash

    @property
    def height(self) -> int:
        """The header height."""
        return self.header.height

    @cached_property
    def tx_ids(self) -> tuple[bytes, ...]:
        """Ids of the transactions, in order."""
        return tuple(tx.tx_id for tx in self.transactions)

    def computed_tx_root(self) -> bytes:
        """Merkle root of ``tx_ids``."""
        return merkle_root(self.tx_ids)

    @cached_property
    def _encoded(self) -> bytes:
        w = Writer().u8(MAGIC_BLOCK).u8(BLOCK_VERSION).bytes_(self.header.encode(), 0xFFFF, 2)
        w.u32(len(self.transactions))
        for tx in self.transactions:
            w.bytes_(tx.encode(), 2**32 - 1)
        return w.getvalue()

    def encode(self) -> bytes:
        """Canonical encoding."""
        return self._encoded

    @property
    def size(self) -> int:
        """Encoded size in bytes."""
        return len(self._encoded)

    @classmethod
    def decode(
        cls,
        data: bytes,
        max_size: int = 1 << 20,
        max_txs: int = 256,
        max_tx_bytes: int = 4096,
    ) -> Block:
        """Strict inverse of ``encode`` with size limits; raises only ``DecodeError``."""
        if not isinstance(data, (bytes, bytearray)):
            raise DecodeError("expected bytes")
        if len(data) > max_size:
            raise DecodeError(f"block of {len(data)} bytes exceeds {max_size}")
        r = Reader(data)
        r.header(MAGIC_BLOCK, (BLOCK_VERSION,))
        header = BlockHeader.decode(r.bytes_(HEADER_SIZE, 2))
        count = r.u32()
        if count > max_txs:
            raise DecodeError(f"{count} transactions exceed {max_txs}")
        txs = tuple(Transaction.decode(r.bytes_(max_tx_bytes), max_tx_bytes) for _ in range(count))
        r.finish()
        return cls(header, txs)
