"""Equivocation evidence: two headers one signer signed at one height on one parent. Pure.

An honest signer signs at most one block on a given parent (its PoA turn comes once per
parent), so two valid signed headers with the same signer, height and parent prove a double
signature. Any authority that sees one reports it in an ``EQUIVOCATION_EVIDENCE`` transaction;
every node executes it identically (``LedgerState.apply_transaction``): the first evidence of a
``(signer, height)`` costs the signer ``EQUIVOCATION_PENALTY`` tokens of balance (down to 0) and
its reputation; later reports of the same pair are included and change nothing but the
reporter's nonce.

Payload (big-endian)::

    version u8 = 1 | header_a bytes(u16) | header_b bytes(u16)      hash(header_a) < hash(header_b)

Headers in ``node.block``'s encoding, signatures included.
"""

from __future__ import annotations

from dataclasses import dataclass

from node import crypto
from node.block import BLOCK_VERSION, HEADER_SIZE, BlockHeader
from node.codec import Reader, Writer
from node.errors import DecodeError, InvalidTransaction
from node.genesis import Genesis
from node.transaction import Transaction, TxKind

EVIDENCE_VERSION = 1
EQUIVOCATION_PENALTY = 10
"""Tokens of balance an equivocator loses per proven ``(signer, height)`` (10 default stakes)."""


@dataclass(frozen=True)
class EquivocationEvidence:
    """Two headers of one equivocation, lower hash first (``of`` orders them)."""

    header_a: BlockHeader
    header_b: BlockHeader

    @classmethod
    def of(cls, first: BlockHeader, second: BlockHeader) -> EquivocationEvidence:
        """The evidence of two headers in canonical order."""
        a, b = sorted((first, second), key=lambda h: h.hash)
        return cls(a, b)

    @property
    def signer(self) -> int:
        """The equivocating signer."""
        return self.header_a.signer

    @property
    def height(self) -> int:
        """The height both headers claim."""
        return self.header_a.height

    def encode(self) -> bytes:
        """Canonical payload bytes."""
        w = Writer().u8(EVIDENCE_VERSION)
        w.bytes_(self.header_a.encode(), HEADER_SIZE, 2).bytes_(
            self.header_b.encode(), HEADER_SIZE, 2
        )
        return w.getvalue()

    @classmethod
    def decode(cls, payload: bytes) -> EquivocationEvidence:
        """Strict inverse of ``encode``; raises only ``DecodeError``."""
        r = Reader(payload)
        version = r.u8()
        if version != EVIDENCE_VERSION:
            raise DecodeError(f"evidence version {version}")
        a = BlockHeader.decode(r.bytes_(HEADER_SIZE, 2))
        b = BlockHeader.decode(r.bytes_(HEADER_SIZE, 2))
        r.finish()
        return cls(a, b)


def check_evidence(genesis: Genesis, evidence: EquivocationEvidence) -> None:
    """Stateless validity of ``evidence``; ``InvalidTransaction("bad_evidence")`` if not."""
    a, b = evidence.header_a, evidence.header_b
    if not a.hash < b.hash:
        raise InvalidTransaction("bad_evidence", "headers not distinct in hash order")
    for h in (a, b):
        if h.version != BLOCK_VERSION or h.chain_id != genesis.genesis_hash:
            raise InvalidTransaction("bad_evidence", "header of another chain or version")
    if (a.signer, a.height, a.parent_hash) != (b.signer, b.height, b.parent_hash):
        raise InvalidTransaction("bad_evidence", "not one signer, height and parent")
    if a.height < 1:
        raise InvalidTransaction("bad_evidence", "height 0 is the genesis")
    key = genesis.public_key(a.signer)
    if key is None:
        raise InvalidTransaction("bad_evidence", f"robot {a.signer} is not an authority")
    for h in (a, b):
        if not crypto.verify(key, h.signing_bytes(), h.signature):
            raise InvalidTransaction("bad_evidence", "a header's signature does not verify")


def evidence_of(genesis: Genesis, tx: Transaction) -> EquivocationEvidence:
    """The checked evidence of an ``EQUIVOCATION_EVIDENCE`` transaction (``InvalidTransaction``
    ``bad_evidence`` when malformed or invalid)."""
    try:
        evidence = EquivocationEvidence.decode(tx.payload)
    except DecodeError as exc:
        raise InvalidTransaction("bad_evidence", str(exc)) from exc
    check_evidence(genesis, evidence)
    return evidence


def make_evidence_tx(
    genesis: Genesis, seed: bytes, sender: int, nonce: int, evidence: EquivocationEvidence
) -> Transaction:
    """A signed ``EQUIVOCATION_EVIDENCE`` transaction."""
    tx = Transaction(
        TxKind.EQUIVOCATION_EVIDENCE, genesis.genesis_hash, sender, nonce, evidence.encode()
    )
    return tx.signed(seed)
