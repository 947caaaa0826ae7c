"""Signed transactions.

Encoding (big-endian)::

    magic 0x54 "T" u8 | version u8 = 1 | kind u8 | chain_id 32 | sender u16 | nonce u64 |
    payload bytes(u32 length) | signature 64

``signing_bytes()`` is the same without the trailing signature; ``tx_id = sha256(signing_bytes)``
(so a signature malleation cannot change the id).
"""

from __future__ import annotations

import functools
import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property

from contracts import LoopClosureProposal
from contracts.odometry import OdometryCommitment
from node import crypto
from node.codec import Reader, Writer, decode_proposal, encode_proposal
from node.errors import DecodeError, InvalidTransaction
from node.genesis import Genesis

MAGIC_TX = 0x54
TX_VERSION = 1
HASH_SIZE = 32
MAX_NONCE = 2**64 - 1
DEFAULT_MAX_TX_BYTES = 4096


class TxKind(IntEnum):
    """Transaction types; new kinds get new numbers (keyframe commitments, votes, ...)."""

    PROPOSE_LOOP_CLOSURE = 1
    COMMIT_ODOMETRY = 2
    """The sender's own odometry increments (``encode_odometry``; ``contracts.odometry``)."""
    EQUIVOCATION_EVIDENCE = 3
    """Two headers one signer signed on one parent (``node.evidence``)."""


@dataclass(frozen=True)
class Transaction:
    """A signed transaction; ``payload`` format depends on ``kind``."""

    kind: TxKind
    chain_id: bytes
    sender: int
    nonce: int
    payload: bytes
    signature: bytes = bytes(64)

    def _write_unsigned(self, w: Writer) -> Writer:
        w.u8(MAGIC_TX).u8(TX_VERSION).u8(int(self.kind)).fixed(self.chain_id, HASH_SIZE)
        w.u16(self.sender).u64(self.nonce).bytes_(self.payload, 2**32 - 1)
        return w

    @cached_property
    def _signing_bytes(self) -> bytes:
        return self._write_unsigned(Writer()).getvalue()

    def signing_bytes(self) -> bytes:
        """Encoding without the signature (what is signed)."""
        return self._signing_bytes

    @cached_property
    def tx_id(self) -> bytes:
        """sha256 of ``signing_bytes()`` (32 bytes)."""
        return crypto.sha256(self._signing_bytes)

    @cached_property
    def _encoded(self) -> bytes:
        return self._signing_bytes + bytes(self.signature)

    def encode(self) -> bytes:
        """Canonical encoding including the signature."""
        return self._encoded

    @property
    def size(self) -> int:
        """Encoded size in bytes."""
        return len(self._encoded)

    def signed(self, seed: bytes) -> Transaction:
        """A copy signed with ``seed``."""
        return Transaction(
            self.kind,
            self.chain_id,
            self.sender,
            self.nonce,
            self.payload,
            crypto.sign(seed, self.signing_bytes()),
        )

    def proposal(self) -> LoopClosureProposal:
        """Decode the payload of a ``PROPOSE_LOOP_CLOSURE`` (``DecodeError`` if malformed)."""
        if self.kind != TxKind.PROPOSE_LOOP_CLOSURE:
            raise DecodeError(f"transaction kind {int(self.kind)} has no proposal")
        return decode_proposal(self.payload)

    def odometry(self) -> OdometryCommitment:
        """Decode the payload of a ``COMMIT_ODOMETRY`` (``DecodeError`` if malformed)."""
        if self.kind != TxKind.COMMIT_ODOMETRY:
            raise DecodeError(f"transaction kind {int(self.kind)} has no odometry")
        return decode_odometry(self.payload)

    @classmethod
    def decode(cls, data: bytes, max_size: int = DEFAULT_MAX_TX_BYTES) -> Transaction:
        """Strict inverse of ``encode``; raises only ``DecodeError``."""
        if not isinstance(data, (bytes, bytearray)):
            raise DecodeError("expected bytes")
        if len(data) > max_size:
            raise DecodeError(f"transaction of {len(data)} bytes exceeds {max_size}")
        r = Reader(data)
        r.header(MAGIC_TX, (TX_VERSION,))
        kind_code = r.u8()
        try:
            kind = TxKind(kind_code)
        except ValueError as exc:
            raise DecodeError(f"unknown transaction kind {kind_code}") from exc
        chain_id = r.fixed(HASH_SIZE)
        sender = r.u16()
        nonce = r.u64()
        payload = r.bytes_(max_size)
        signature = r.fixed(crypto.SIGNATURE_SIZE)
        r.finish()
        return cls(kind, chain_id, sender, nonce, payload, signature)


MAGIC_ODOMETRY = 0x4F
ODOMETRY_VERSION = 1
MAX_ODOMETRY_ENTRIES = 32
"""Increments per ``COMMIT_ODOMETRY`` (96 bytes each: the transaction stays under 4 KiB)."""


def encode_odometry(c: OdometryCommitment) -> bytes:
    """``magic 0x4F | version 1 | robot u16 | first keyframe u32 | count u16 | count x
    (dx, dy, dtheta, 9 covariance entries row-major) f64``."""
    if not 1 <= len(c.entries) <= MAX_ODOMETRY_ENTRIES:
        raise ValueError(f"a commitment holds 1..{MAX_ODOMETRY_ENTRIES} increments")
    w = Writer().u8(MAGIC_ODOMETRY).u8(ODOMETRY_VERSION)
    w.u16(c.robot).u32(c.first_keyframe).u16(len(c.entries))
    for increment, covariance in c.entries:
        for v in (*increment, *covariance):
            w.f64(float(v))
    return w.getvalue()


def decode_odometry(data: bytes) -> OdometryCommitment:
    """Inverse of ``encode_odometry``; raises only ``DecodeError`` (finite floats only).

    Memoised on the bytes (bounded LRU), like proposals: every node decodes each commitment
    when it is gossiped, verified in a block and executed."""
    if isinstance(data, bytes):
        return _decode_odometry_bytes(data)
    return _decode_odometry_uncached(bytes(data))


@functools.lru_cache(maxsize=4096)
def _decode_odometry_bytes(data: bytes) -> OdometryCommitment:
    return _decode_odometry_uncached(data)


def _decode_odometry_uncached(data: bytes) -> OdometryCommitment:
    r = Reader(data)
    r.header(MAGIC_ODOMETRY, (ODOMETRY_VERSION,))
    robot, first, count = r.u16(), r.u32(), r.u16()
    if not 1 <= count <= MAX_ODOMETRY_ENTRIES:
        raise DecodeError(f"odometry commitment of {count} increments")
    block = r.fixed(96 * count)
    r.finish()
    values = struct.unpack(f">{12 * count}d", block)
    if not all(map(math.isfinite, values)):
        raise DecodeError("odometry commitment holds a non-finite float")
    entries = tuple((values[k : k + 3], values[k + 3 : k + 12]) for k in range(0, 12 * count, 12))
    return OdometryCommitment(robot, first, entries)


def make_odometry_tx(
    genesis: Genesis, seed: bytes, sender: int, nonce: int, commitment: OdometryCommitment
) -> Transaction:
    """A signed ``COMMIT_ODOMETRY`` transaction."""
    tx = Transaction(
        TxKind.COMMIT_ODOMETRY, genesis.genesis_hash, sender, nonce, encode_odometry(commitment)
    )
    return tx.signed(seed)


def make_proposal_tx(
    genesis: Genesis, seed: bytes, sender: int, nonce: int, proposal: LoopClosureProposal
) -> Transaction:
    """A signed ``PROPOSE_LOOP_CLOSURE`` transaction."""
    tx = Transaction(
        TxKind.PROPOSE_LOOP_CLOSURE,
        genesis.genesis_hash,
        sender,
        nonce,
        encode_proposal(proposal),
    )
    return tx.signed(seed)


def verify_transaction(genesis: Genesis, tx: Transaction) -> None:
    """Stateless checks; raise ``InvalidTransaction`` with a reason code.

    Checks, in order: chain id, size, sender is an authority, signature, payload decodes (and
    validates), proposal sender equals tx sender (a proposal) or the evidence holds
    (``node.evidence.check_evidence``). Nonces are checked against state elsewhere.
    """
    if tx.chain_id != genesis.genesis_hash:
        raise InvalidTransaction("wrong_chain")
    if tx.size > genesis.max_tx_bytes:
        raise InvalidTransaction("too_large", f"{tx.size} bytes")
    key = genesis.public_key(tx.sender)
    if key is None:
        raise InvalidTransaction("unknown_sender", f"robot {tx.sender}")
    if not crypto.verify(key, tx.signing_bytes(), tx.signature):
        raise InvalidTransaction("bad_signature")
    if tx.kind == TxKind.PROPOSE_LOOP_CLOSURE:
        try:
            proposal = tx.proposal()
        except DecodeError as exc:
            raise InvalidTransaction("bad_payload", str(exc)) from exc
        if proposal.sender != tx.sender:
            raise InvalidTransaction("sender_mismatch")
    elif tx.kind == TxKind.COMMIT_ODOMETRY:
        try:
            commitment = tx.odometry()
        except DecodeError as exc:
            raise InvalidTransaction("bad_payload", str(exc)) from exc
        if commitment.robot != tx.sender:
            raise InvalidTransaction("sender_mismatch")
    elif tx.kind == TxKind.EQUIVOCATION_EVIDENCE:
        from node.evidence import evidence_of  # node.evidence needs node.block, which needs us

        evidence_of(genesis, tx)
    else:  # pragma: no cover - no other kind exists yet
        raise InvalidTransaction("unknown_kind")
