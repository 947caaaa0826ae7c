"""Exceptions raised by the node core (codec, crypto, genesis, ledger, store).

Hierarchy::

    NodeError                   base of everything ``node`` raises
    ├── DecodeError             malformed bytes (truncated, trailing, bad length, bad value);
    │                           the message is one line; the only error a decoder raises
    ├── InvalidSignature        an Ed25519 signature that does not verify
    │                           (``crypto.check_signature``)
    ├── InvalidTransaction      a transaction refused by the ledger; ``reason`` short code
    ├── InvalidBlock            a block refused by the ledger; ``reason`` short code, one of
    │                           ``BLOCK_REASONS``
    ├── StoreError              the SQLite store cannot be opened or does not match
    │   └── StoreCorrupted      a torn or corrupted store; the message names the file
    ├── GenesisError            a genesis file or value that is invalid; one line naming the file
    └── KeyFileError            a key file that cannot be read; one line naming the file

Contract refusals (``contracts.RefusalReason``) are *not* errors: a refused proposal is still a
valid transaction and is included in blocks with its refused status.
"""

from __future__ import annotations

BLOCK_REASONS = (
    "bad_encoding",
    "bad_signature",
    "unknown_signer",
    "wrong_difficulty",
    "bad_tx_root",
    "bad_state_root",
    "signer_limit",
    "timestamp",
    "bad_parent",
    "bad_height",
    "wrong_chain",
    "too_large",
    "bad_tx",
    "bad_version",
)
"""Short codes of ``InvalidBlock.reason``."""

TX_REASONS = (
    "wrong_chain",
    "unknown_sender",
    "bad_signature",
    "bad_payload",
    "sender_mismatch",
    "too_large",
    "replay",
    "nonce_gap",
    "unknown_kind",
)
"""Short codes of ``InvalidTransaction.reason``."""


class NodeError(Exception):
    """Base class of node exceptions."""


class DecodeError(NodeError):
    """Malformed bytes; the message is one line."""


class InvalidSignature(NodeError):
    """An Ed25519 signature does not verify."""


class Unauthenticated(NodeError):
    """A message that must be sealed by the simulator's key (``node.sealed``) is not:
    ``reason`` is ``unsigned``, ``unknown_signer`` or ``bad_signature``."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


class InvalidTransaction(NodeError):
    """A transaction refused by the ledger; ``reason`` is a short code from ``TX_REASONS``."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


class InvalidBlock(NodeError):
    """A block refused by the ledger; ``reason`` is a short code from ``BLOCK_REASONS``."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


class StoreError(NodeError):
    """The store cannot be opened, written, or belongs to another swarm/schema."""


class StoreCorrupted(StoreError):
    """A torn or corrupted store; never silently used."""


class GenesisError(NodeError):
    """An invalid genesis file or value."""


class KeyFileError(NodeError):
    """A key file that cannot be read or is malformed."""
