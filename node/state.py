"""Ledger state: the loop-closure contract plus nonces and proposal provenance.

``state_root = sha256(version u8 | N u32 | N x (robot u16, next nonce u64) |
contract.encode_state())`` with robots ascending.
"""

from __future__ import annotations

from contracts import LoopClosureContract, ProposalOutcome
from node import crypto
from node.codec import Writer
from node.errors import InvalidTransaction
from node.genesis import Genesis
from node.transaction import Transaction, TxKind

STATE_ROOT_VERSION = 1


class LedgerState:
    """Mutable post-state of a block; ``copy()`` before executing on another branch."""

    def __init__(self, genesis: Genesis) -> None:
        self.contract = LoopClosureContract(genesis.contract_params, genesis.authority_ids)
        self.nonces: dict[int, int] = dict.fromkeys(genesis.authority_ids, 0)
        self.proposal_txs: list[tuple[bytes, int]] = []
        """Per contract proposal index: ``(tx id, block height)``."""
        self.validated_at: dict[int, int] = {}
        """Contract proposal index -> height of the block that validated it (provenance only)."""
        self._root: bytes | None = None
        """``state_root()`` memo; every mutation goes through ``apply_transaction``, which
        clears it."""

    def next_nonce(self, sender: int) -> int:
        """Nonce the next transaction of ``sender`` must carry."""
        return self.nonces.get(sender, 0)

    def apply_transaction(self, tx: Transaction, height: int) -> ProposalOutcome:
        """Apply a transaction already checked by ``verify_transaction``.

        Raises ``InvalidTransaction`` ``replay`` (nonce already used) or ``nonce_gap`` (nonce
        ahead) without changing anything. Contract refusals are outcomes, not errors.
        """
        expected = self.next_nonce(tx.sender)
        if tx.nonce < expected:
            raise InvalidTransaction("replay", f"nonce {tx.nonce} < {expected}")
        if tx.nonce > expected:
            raise InvalidTransaction("nonce_gap", f"nonce {tx.nonce} > {expected}")
        if tx.kind != TxKind.PROPOSE_LOOP_CLOSURE:  # pragma: no cover - single kind today
            raise InvalidTransaction("unknown_kind")
        proposal = tx.proposal()
        self._root = None
        self.nonces[tx.sender] = expected + 1
        outcome = self.contract.propose(proposal)
        self.proposal_txs.append((tx.tx_id, height))
        for index in outcome.newly_validated:
            self.validated_at[index] = height
        return outcome

    def copy(self) -> LedgerState:
        """An independent copy."""
        other = LedgerState.__new__(LedgerState)
        other.contract = self.contract.copy()
        other.nonces = dict(self.nonces)
        other.proposal_txs = list(self.proposal_txs)
        other.validated_at = dict(self.validated_at)
        other._root = self._root
        return other

    def state_root(self) -> bytes:
        """Canonical digest of the state (memoised until the next transaction)."""
        if self._root is not None:
            return self._root
        w = Writer().u8(STATE_ROOT_VERSION).u32(len(self.nonces))
        for robot in sorted(self.nonces):
            w.u16(robot).u64(self.nonces[robot])
        self._root = crypto.sha256(w.getvalue() + self.contract.encode_state())
        return self._root
