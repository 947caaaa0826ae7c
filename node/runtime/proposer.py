"""What this node itself puts on the chain: its loop-closure proposals and its blocks.

Inputs: our ``LoopClosureMeasurement``s (``on_measurement``, from ``robot/<us>/sensor``) and the
scheduler (``produce_block`` each tick; ``OwnBacklog.retry``). Outputs: signed proposal
transactions with consecutive nonces, admitted to our mempool and published on
``robot/<us>/tx``; our PoA blocks when our turn is due, imported and published on
``robot/<us>/block``; the mempool persisted (``NodeStore.save_mempool``) after every own
proposal and before it is gossiped, so nothing we measured is lost across kill -9 and nothing
we sent is unknown to us after a restart.

A Byzantine node's attack (``NodeConfig.attack``, ``node.attacks``) runs here, where real
malicious firmware would: it may distort a proposal, inject proposals or raw payloads after a
transaction and before each block, and replace or forge the blocks we produce. It sees the
node through an ``AttackContext`` and never touches runtime state.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from contracts import LoopClosureProposal
from contracts.odometry import OdometryCommitment, OdometryEntry
from contracts.se2 import IDENTITY
from node.attacks import AttackContext, BlockPlan, Injection
from node.evidence import EquivocationEvidence, make_evidence_tx
from node.messages import LoopClosureMeasurement
from node.runtime.chain import ChainGossip
from node.runtime.context import NodeContext
from node.runtime.ports import NodeStore
from node.transaction import (
    MAX_ODOMETRY_ENTRIES,
    Transaction,
    TxKind,
    make_odometry_tx,
    make_proposal_tx,
)

BACKLOG_VERDICTS = ("nonce_too_far", "sender_quota", "mempool_full")
"""Mempool verdicts on our own transactions that mean "not yet": they wait in the backlog."""
MAX_BACKLOG = 100_000
"""Own transactions kept waiting at most (a day of a robot's measurements)."""
MAX_MEASURED = 65_536
"""Measurements remembered to refuse a replayed one (forgotten all at once beyond that)."""


class OwnBacklog:
    """Our own transactions the mempool cannot take yet, and the mempool's persistence.

    When the mempool cannot take an own transaction (a stalled chain keeps our nonces more
    than the ledger's window ahead, or the mempool is full) it waits here, in nonce order, and
    goes out as the chain moves on: our own measurements exist nowhere else. The stored
    mempool is the ledger's mempool plus this backlog.
    """

    def __init__(self, ctx: NodeContext) -> None:
        self._ctx = ctx
        self.pending: deque[Transaction] = deque()
        self._unsent: list[Transaction] = []
        """Own transactions admitted but not yet persisted, so not yet gossiped."""

    def load(self, store: NodeStore) -> None:
        """Admit the stored mempool at start-up; own transactions it cannot take wait here."""
        ctx = self._ctx
        backlog = []
        for tx in store.load_mempool():
            verdict = ctx.ledger.add_transaction(tx)
            if verdict in BACKLOG_VERDICTS and tx.sender == ctx.robot:
                backlog.append(tx)
        self.pending.extend(sorted(backlog, key=lambda tx: tx.nonce))

    def drain(self) -> bool:
        """Admit backlogged own transactions while the ledger takes them (gossiped by the next
        ``save_mempool``)."""
        ctx = self._ctx
        moved = False
        backlog = self.pending
        while backlog:
            tx = backlog[0]
            verdict = ctx.ledger.add_transaction(tx)
            if verdict in BACKLOG_VERDICTS:
                break
            backlog.popleft()
            moved = True
            if verdict == "accepted":
                self._unsent.append(tx)
            elif verdict != "duplicate":
                ctx.drop(f"own_tx:{verdict}")
        return moved

    def retry(self) -> None:
        """Drain what the chain now takes (each tick); persist when something moved."""
        if self.pending and self.drain():
            self.save_mempool()

    def admitted(self, tx: Transaction) -> None:
        """Our ``tx`` entered the mempool: gossip it once it is persisted."""
        self._unsent.append(tx)

    def save_mempool(self) -> None:
        """Persist the mempool and our backlog (own transactions survive a kill -9), then
        gossip the own transactions admitted since: nothing leaves that a restart would lose.
        A failed write (``StoreError``) sends nothing; the next save sends them."""
        ctx = self._ctx
        if ctx.store is not None:
            ctx.store.save_mempool([*ctx.ledger.mempool_transactions(), *self.pending])
        unsent, self._unsent = self._unsent, []
        for tx in unsent:
            if ctx.ledger.in_mempool(tx.tx_id):
                ctx.publish("tx", tx.encode())


class Proposer:
    """Signs and sends this node's proposals, produces its blocks, and hosts its attack."""

    def __init__(
        self,
        ctx: NodeContext,
        backlog: OwnBacklog,
        chain: ChainGossip,
        own_odometry: Callable[[], Mapping[int, OdometryEntry]] | None = None,
    ) -> None:
        self._ctx = ctx
        self._backlog = backlog
        self._chain = chain
        self._own_odometry = own_odometry
        """Our own keyframe increments (``OwnOdometry``), committed by ``commit_odometry``."""
        config = ctx.config
        self.rng = np.random.default_rng([config.seed, config.robot])
        self.attack_memory: dict[str, Any] = {}  # the attack's scratch state (node.attacks)
        self._measured: set[tuple[object, ...]] = set()  # edge keys proposed this process
        self.nonce = ctx.ledger.state.next_nonce(ctx.robot)
        self._reported = 0
        """Entries of ``ledger.equivocations`` already considered for evidence."""
        log = ctx.ledger.state.contract.odometry.get(ctx.robot)
        self.odometry_next = 1 if log is None else log.next_keyframe
        """Our next keyframe to commit (``COMMIT_ODOMETRY``)."""
        for tx in (*ctx.ledger.mempool_transactions(), *backlog.pending):
            if tx.sender == ctx.robot:
                self.nonce = max(self.nonce, tx.nonce + 1)
                if tx.kind == TxKind.COMMIT_ODOMETRY:
                    c = tx.odometry()  # admitted: it decodes
                    self.odometry_next = max(self.odometry_next, c.first_keyframe + len(c.entries))

    def on_measurement(self, msg: LoopClosureMeasurement) -> None:
        """Our front end's loop closure: propose it (as the attack, if any, distorts it)."""
        ctx = self._ctx
        if msg.sender != ctx.robot:
            ctx.drop("sensor:not_our_measurement")
            return
        proposal = msg.to_proposal()
        edge = proposal.edge_key
        if edge in self._measured:
            ctx.drop("sensor:duplicate")  # a replayed measurement must not burn our stake
            return
        if ctx.config.attack is not None:
            proposal = ctx.config.attack.distort(proposal, self.attack_context())
        self.commit_odometry(full_only=False)  # our keyframes before the closure naming one
        self.propose(proposal)
        if len(self._measured) >= MAX_MEASURED:
            self._measured.clear()
        self._measured.add(edge)  # only once proposed: a failed write lets the sensor retry

    def commit_odometry(self, full_only: bool = True) -> None:
        """Commit our new contiguous keyframe increments (``COMMIT_ODOMETRY``, up to
        ``MAX_ODOMETRY_ENTRIES`` each) when the contract closes cycles through odometry: the
        contract can then check loop closures that share no keyframe (``contracts.cycles``).
        ``full_only`` (the periodic call) commits full transactions only, so that odometry costs
        one transaction per ``MAX_ODOMETRY_ENTRIES`` keyframes plus one per own proposal."""
        ctx = self._ctx
        if self._own_odometry is None or not ctx.genesis.contract_params.odometry_cycles:
            return
        entries = self._own_odometry()
        committed = False
        while self.odometry_next in entries:
            first = self.odometry_next
            if full_only and first + MAX_ODOMETRY_ENTRIES - 1 not in entries:
                break
            batch: list[OdometryEntry] = []
            kf = first
            while kf in entries and len(batch) < MAX_ODOMETRY_ENTRIES:
                batch.append(entries[kf])
                kf += 1
            self._backlog.drain()
            commitment = OdometryCommitment(ctx.robot, first, tuple(batch))
            tx = make_odometry_tx(ctx.genesis, ctx.seed, ctx.robot, self.nonce, commitment)
            if self._submit_tx(tx) is None:
                return
            self.odometry_next = kf
            committed = True
            ctx.counters["odometry_committed"] += len(batch)
        if committed:
            self._backlog.save_mempool()

    def propose(self, proposal: LoopClosureProposal) -> None:
        """Submit ``proposal``, persist the mempool, then run the attack's after-hook."""
        tx = self._submit(proposal)
        if tx is None:
            return
        attack = self._ctx.config.attack
        if attack is not None:
            self._inject(attack.after_transaction(tx, self.attack_context()))

    def _submit(self, proposal: LoopClosureProposal) -> Transaction | None:
        """Sign ``proposal`` with the next nonce and ``_submit_tx`` it."""
        ctx = self._ctx
        self._backlog.drain()
        return self._submit_tx(
            make_proposal_tx(ctx.genesis, ctx.seed, ctx.robot, self.nonce, proposal)
        )

    def report_equivocations(self) -> None:
        """Put on chain, once, the evidence of each equivocation our ledger saw: two blocks one
        signer signed on one parent (``node.evidence``), unless the chain or our mempool
        already holds a proof of that ``(signer, height)``."""
        ctx = self._ctx
        ledger = ctx.ledger
        seen = ledger.equivocations
        while self._reported < len(seen):
            e = seen[self._reported]
            self._reported += 1
            a, b = ledger.block(e.hash_a), ledger.block(e.hash_b)
            if a is None or b is None or a.header.parent_hash != b.header.parent_hash:
                continue
            key = (e.signer, e.height)
            if e.signer == ctx.robot or key in ledger.state.equivocators:
                continue
            if key in _evidence_in(ledger.mempool_transactions()):
                continue
            evidence = EquivocationEvidence.of(a.header, b.header)
            self._backlog.drain()
            tx = make_evidence_tx(ctx.genesis, ctx.seed, ctx.robot, self.nonce, evidence)
            if self._submit_tx(tx) is not None:
                ctx.counters["evidence_reported"] += 1

    def _submit_tx(self, tx: Transaction) -> Transaction | None:
        """Admit our ``tx`` (signed with ``self.nonce``), persist the mempool, then gossip it;
        it waits in the backlog behind earlier own transactions or while the mempool refuses
        it as "not yet" (``BACKLOG_VERDICTS``). ``StoreError`` when the write fails: the
        transaction is kept (its nonce used) and goes out with the next successful write."""
        ctx, backlog = self._ctx, self._backlog
        if backlog.pending or (verdict := ctx.ledger.add_transaction(tx)) in BACKLOG_VERDICTS:
            if len(backlog.pending) >= MAX_BACKLOG:
                ctx.drop("own_tx:backlog_full")
                return None
            backlog.pending.append(tx)
            ctx.counters["own_tx_backlogged"] += 1
        elif verdict != "accepted":
            ctx.drop(f"own_tx:{verdict}")
            return None
        else:
            backlog.admitted(tx)
        self.nonce += 1
        backlog.save_mempool()
        return tx

    def produce_block(self) -> None:
        """Build, import and publish our block when our PoA turn is due (attack hooks around)."""
        ctx = self._ctx
        attack = ctx.config.attack
        if attack is not None:
            self._inject(attack.before_block(self.attack_context()))
        due = ctx.ledger.next_block_time_ms(ctx.robot)
        now_ms = ctx.now_ms()
        if due is None or now_ms < due:
            return
        # A chain that stalled (signer limit, partition) resumes at the current time, never
        # with a back-dated timestamp: block times are when blocks were made.
        block = ctx.ledger.build_block(ctx.robot, ctx.seed, max(due, now_ms))
        if block is None:
            return
        plan = BlockPlan(keep=(block,))
        if attack is not None:
            plan = attack.produce(block, self.attack_context())
        for kept in plan.keep:
            if self._chain.import_block(kept, relay=False):
                ctx.counters["blocks_produced"] += 1
                ctx.publish("block", kept.encode())
        for forged in plan.forged:
            ctx.publish("block", forged.encode())

    # -- attacks (node.attacks: a Byzantine node's hooks) ------------------------------------------

    def attack_context(self) -> AttackContext:
        """What an attack may see of this node now."""
        ctx = self._ctx
        return AttackContext(
            ctx.robot,
            ctx.genesis,
            ctx.seed,
            ctx.ledger,
            self.rng,
            ctx.now,
            self.nonce,
            self.attack_memory,
            ctx.counters,
            ctx.config.start_pose or IDENTITY,
        )

    def _inject(self, injection: Injection) -> None:
        """Sign and send an attack's proposals, publish its raw payloads."""
        for proposal in injection.proposals:
            self._submit(proposal)
        for topic, payload in injection.payloads:
            self._ctx.publish(topic, payload)


def _evidence_in(txs: tuple[Transaction, ...]) -> set[tuple[int, int]]:
    """``(signer, height)`` of the equivocation evidence among ``txs``."""
    out = set()
    for tx in txs:
        if tx.kind == TxKind.EQUIVOCATION_EVIDENCE:
            evidence = EquivocationEvidence.decode(tx.payload)  # admitted: it decodes
            out.add((evidence.signer, evidence.height))
    return out
