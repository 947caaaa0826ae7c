"""Ledger state: the loop-closure contract (proposals and signed odometry) plus nonces and
proposal provenance.

``state_root = sha256(version u8 | N u32 | N x (robot u16, next nonce u64) |
[E u32 | E x (signer u16, height u64)] | contract.encode_state())`` with robots ascending; the
bracketed equivocators (proven by evidence, ascending) only once there is one.
"""

from __future__ import annotations

from contracts import LoopClosureContract, ProposalOutcome
from node import crypto
from node.codec import Writer
from node.errors import InvalidTransaction
from node.evidence import EQUIVOCATION_PENALTY, EquivocationEvidence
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
        self.equivocators: set[tuple[int, int]] = set()
        """``(signer, height)`` pairs proven on chain by equivocation evidence (penalised once)."""
        self.validated_at: dict[int, int] = {}
        """Contract proposal index -> height of the block that validated it (provenance only)."""
        self._root: bytes | None = None
        """``state_root()`` memo; every mutation goes through ``apply_transaction``, which
        clears it."""

    def next_nonce(self, sender: int) -> int:
        """Nonce the next transaction of ``sender`` must carry."""
        return self.nonces.get(sender, 0)

    def apply_transaction(self, tx: Transaction, height: int) -> ProposalOutcome | None:
        """Apply a transaction already checked by ``verify_transaction``; a proposal's outcome.

        Raises ``InvalidTransaction`` ``replay`` (nonce already used) or ``nonce_gap`` (nonce
        ahead) without changing anything. Contract refusals are outcomes, not errors; so is
        evidence of an equivocation already penalised (``None`` for evidence).
        """
        expected = self.next_nonce(tx.sender)
        if tx.nonce < expected:
            raise InvalidTransaction("replay", f"nonce {tx.nonce} < {expected}")
        if tx.nonce > expected:
            raise InvalidTransaction("nonce_gap", f"nonce {tx.nonce} > {expected}")
        if tx.kind == TxKind.EQUIVOCATION_EVIDENCE:
            self._apply_evidence(tx)
            return None
        if tx.kind == TxKind.COMMIT_ODOMETRY:
            self._root = None
            self.nonces[tx.sender] = expected + 1
            # A refused commitment (gap, overlap, bad covariance) changes nothing but the nonce.
            self.contract.commit_odometry(tx.odometry())
            return None
        if tx.kind != TxKind.PROPOSE_LOOP_CLOSURE:  # pragma: no cover - verified before
            raise InvalidTransaction("unknown_kind")
        proposal = tx.proposal()
        self._root = None
        self.nonces[tx.sender] = expected + 1
        outcome = self.contract.propose(proposal)
        self.proposal_txs.append((tx.tx_id, height))
        for index in outcome.newly_validated:
            self.validated_at[index] = height
        return outcome

    def _apply_evidence(self, tx: Transaction) -> None:
        """Penalise the first proof of a ``(signer, height)`` equivocation (``node.evidence``)."""
        evidence = EquivocationEvidence.decode(tx.payload)  # checked by verify_transaction
        self._root = None
        self.nonces[tx.sender] += 1
        key = (evidence.signer, evidence.height)
        if key not in self.equivocators:
            self.equivocators.add(key)
            self.contract.penalise(evidence.signer, EQUIVOCATION_PENALTY)

    def copy(self) -> LedgerState:
        """An independent copy."""
        other = LedgerState.__new__(LedgerState)
        other.contract = self.contract.copy()
        other.nonces = dict(self.nonces)
        other.proposal_txs = list(self.proposal_txs)
        other.validated_at = dict(self.validated_at)
        other.equivocators = set(self.equivocators)
        other._root = self._root
        return other

    def state_root(self) -> bytes:
        """Canonical digest of the state (memoised until the next transaction)."""
        if self._root is not None:
            return self._root
        w = Writer().u8(STATE_ROOT_VERSION).u32(len(self.nonces))
        for robot in sorted(self.nonces):
            w.u16(robot).u64(self.nonces[robot])
        if self.equivocators:  # absent until the first evidence: older roots are unchanged
            w.u32(len(self.equivocators))
            for signer, height in sorted(self.equivocators):
                w.u16(signer).u64(height)
        self._root = crypto.sha256(w.getvalue() + self.contract.encode_state())
        return self._root
