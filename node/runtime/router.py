"""The node runtime: one robot's whole service as a single-threaded, sans-I/O state machine.

``NodeRuntime`` owns every piece of mutable node state (ledger, mempool, pose graphs, proximity,
counters). It never touches a socket, a clock or a thread: the driver (``node.service`` over
Zenoh, or ``node.transport.memory`` in-process) feeds it events and executes what it asks for.

Inputs::

    handle(key, payload)          a publication (sensor, clock, proximity, gossip, control)
    handle_query(key, payload)    a query on our ``chain`` or ``state`` queryable -> replies
    handle_reply(tag, payload)    one reply to a request we made; handle_reply_done(tag)
    finish()                      end of run: final optimisation and status

Outputs: ``drain()`` returns the queued ``Publish`` and ``Request`` actions.

Time is the simulator's clock (``ClockTick.t``, simulated seconds); block production, head
announcements, status and optimisation are scheduled on it in ``_tick``. Messages from a peer
are processed only while the latest proximity graph says the peer is in range (radio range in
the field); the robot id in a gossip key is the publishing robot. While a proximity graph carries
a delay (the process swarm's ``delay`` fault), peer publications and sync replies are held that
long first (``node.ingress``). Keyframes our sensor published while this node was down are
fetched from the sensor's log (``simulator.keyframe_log``), or bridged from the next one's
dead-reckoned pose when nobody answers (``_bridge_odometry_gaps``), and neighbours relay
old pose-graph chunks to a node that lacks them even within their relay cooldown.
"""

from __future__ import annotations

import functools
import json
import logging
from collections import Counter, deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from contracts import LoopClosureProposal
from node import crypto
from node.attacks import AttackContext, BlockPlan, Injection
from node.block import Block
from node.errors import DecodeError, NodeError
from node.genesis import Genesis
from node.keys import Keys
from node.ledger import INVALID, KNOWN, ORPHAN, Ledger
from node.mapping.estimate import MapEstimate
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from node.messages import (
    ClockTick,
    KeyframeMsg,
    LoopClosureMeasurement,
    Message,
    ProximityGraph,
    SceneObservation,
    decode_message,
)
from node.runtime.actions import Action, Request
from node.runtime.config import Mode, NodeConfig
from node.runtime.context import NodeContext
from node.runtime.documents import Documents
from node.runtime.local_map import LocalMap
from node.runtime.own_odometry import OwnOdometry
from node.runtime.ports import NodeStore, Optimiser
from node.runtime.pose_graph_relay import PoseGraphRelay, pose_graph_summary
from node.runtime.proximity import Proximity
from node.transaction import Transaction, make_proposal_tx
from node.wire import (
    HeadAnnouncement,
    SyncRequest,
    decode_sync_reply,
    encode_sync_reply,
)

log = logging.getLogger("bftslam.node")

BACKLOG_VERDICTS = ("nonce_too_far", "mempool_full")
"""Mempool verdicts on our own transactions that mean "not yet": they wait in the backlog."""
MAX_BACKLOG = 100_000
"""Own transactions kept waiting at most (a day of a robot's measurements)."""

MAX_JSON_BYTES = 1 << 16


def decode_broadcast(payload: bytes) -> Message:
    """``decode_message`` for swarm-wide broadcasts (clock, proximity), memoised on the bytes.

    Every node of a process (the in-process swarm, or a host running several nodes) receives the
    same tick; messages are frozen, so one decoding serves them all. Errors are not memoised.
    """
    if isinstance(payload, bytes):
        return _decode_broadcast_bytes(payload)
    return decode_message(payload)


@functools.lru_cache(maxsize=16)
def _decode_broadcast_bytes(payload: bytes) -> Message:
    return decode_message(payload)


@dataclass
class _Schedule:
    next_head: float = 0.0
    next_status: float = 0.0
    next_full_status: float = 0.0
    next_pgo: float = 0.0
    next_posegraph: float = 0.0


class NodeRuntime:
    """The state machine of one robot node (see module docstring)."""

    def __init__(
        self,
        config: NodeConfig,
        genesis: Genesis,
        seed: bytes,
        store: NodeStore | None = None,
        *,
        optimiser: Optimiser,
    ) -> None:
        if not genesis.is_authority(config.robot):
            raise NodeError(f"robot {config.robot} is not an authority of swarm {genesis.swarm}")
        if crypto.public_key(seed) != genesis.public_key(config.robot):
            raise NodeError(f"the key does not match robot {config.robot}'s key in the genesis")
        ledger = store.load_ledger(mempool=False) if store is not None else Ledger(genesis)
        self.ctx = ctx = NodeContext(config, genesis, seed, store, ledger)
        self.proximity = Proximity(ctx)
        self.rng = np.random.default_rng([config.seed, config.robot])
        self.clock_seen = False
        self.pose_graph = PoseGraph()
        self.pose_graph.add_robot(self.robot)
        self.relay = PoseGraphRelay(ctx, self.pose_graph)
        self.odometry = OwnOdometry(ctx, self.pose_graph, self.relay)
        self._sync_pending: set[int] = set()
        self._schedule = _Schedule()
        self.documents = Documents(ctx, self.proximity, self.pose_graph)
        self.local_map = LocalMap(ctx, self.pose_graph, optimiser, self.documents)
        self._attack_memory: dict[str, Any] = {}  # the attack's scratch state (node.attacks)
        self._nonce = self.ledger.state.next_nonce(self.robot)
        self._backlog: deque[Transaction] = deque()  # own txs the mempool cannot take yet
        if store is not None:
            backlog = []
            for tx in store.load_mempool():
                verdict = self.ledger.add_transaction(tx)
                if verdict in BACKLOG_VERDICTS and tx.sender == self.robot:
                    backlog.append(tx)
            self._backlog.extend(sorted(backlog, key=lambda tx: tx.nonce))
            self.odometry.restore(store)
        for tx in (*self.ledger.mempool_transactions(), *self._backlog):
            if tx.sender == self.robot:
                self._nonce = max(self._nonce, tx.nonce + 1)

    # -- the shared context, as the runtime's own attributes -----------------------------------

    @property
    def config(self) -> NodeConfig:
        return self.ctx.config

    @property
    def robot(self) -> int:
        return self.ctx.robot

    @property
    def genesis(self) -> Genesis:
        return self.ctx.genesis

    @property
    def keys(self) -> Keys:
        return self.ctx.keys

    @property
    def ledger(self) -> Ledger:
        return self.ctx.ledger

    @property
    def counters(self) -> Counter[str]:
        return self.ctx.counters

    @property
    def outbox(self) -> list[Action]:
        return self.ctx.outbox

    @property
    def now(self) -> float:
        """The simulated time of the latest clock tick (seconds)."""
        return self.ctx.now

    @now.setter
    def now(self, t: float) -> None:
        self.ctx.now = t

    @property
    def finished(self) -> bool:
        return self.ctx.finished

    @property
    def neighbours(self) -> frozenset[int]:
        return self.proximity.neighbours

    @property
    def ingress_delay_s(self) -> float:
        return self.proximity.delay_s

    @property
    def _seed(self) -> bytes:
        return self.ctx.seed

    @property
    def _store(self) -> NodeStore | None:
        return self.ctx.store

    # -- driver interface ------------------------------------------------------------------------

    def drain(self) -> list[Action]:
        """Return and clear the queued actions."""
        ctx = self.ctx
        actions, ctx.outbox = ctx.outbox, []
        return actions

    def subscriptions(self) -> list[str]:
        """Key expressions the driver must subscribe to for this node."""
        k = self.keys
        return [
            k.swarm_topic("clock"),
            k.swarm_topic("proximity"),
            k.swarm_topic("control"),
            k.robot(self.robot, "sensor"),
            k.all_robots("tx"),
            k.all_robots("block"),
            k.all_robots("head"),
            k.all_robots("posegraph"),
        ]

    def queryables(self) -> list[str]:
        """Keys the driver must serve for this node."""
        return [self.keys.robot(self.robot, "chain"), self.keys.robot(self.robot, "state")]

    def announce(self) -> None:
        """Publish our head and a full status now (at start-up: tells the swarm we are up)."""
        self._announce_head()
        self.documents.publish_status(full=True)

    def handle(self, key: str, payload: bytes) -> None:
        """Process one publication; never raises on bad input (it is counted and dropped)."""
        parsed = self.keys.parse(key)
        if parsed is None:
            self._drop("unknown_key")
            return
        source, topic = parsed
        try:
            if source is None:
                self._handle_swarm(topic, payload)
            elif source == self.robot:
                if topic == "sensor":
                    self._handle_sensor(payload)
                # our own gossip echoed back: nothing to do
            elif not self.proximity.in_range(source):
                self._drop("out_of_range")
            elif not self.proximity.held_back(("sample", source, topic, payload)):
                self._handle_peer(source, topic, payload)
        except DecodeError as exc:
            self._drop(f"decode:{topic}", str(exc))

    def _handle_peer(self, source: int, topic: str, payload: bytes) -> None:
        """A publication of robot ``source`` in range (``DecodeError`` on bad input)."""
        if topic == "tx":
            self._handle_tx(payload)
        elif topic == "block":
            self._handle_block(source, payload)
        elif topic == "head":
            self._handle_head(source, payload)
        elif topic == "posegraph":
            self.relay.handle_chunk(payload)
        else:
            self._drop(f"unexpected_topic:{topic}")

    def _release_held(self) -> None:
        """Handle the held deliveries that are due, in arrival order."""
        for delivery in self.proximity.due():
            kind = delivery[0]
            if kind == "sample":
                _, source, topic, payload = delivery
                try:
                    self._handle_peer(source, topic, payload)
                except DecodeError as exc:
                    self._drop(f"decode:{topic}", str(exc))
            elif kind == "reply":
                self._handle_reply(delivery[1], delivery[2])
            else:
                self._handle_reply_done(delivery[1])

    def handle_query(self, key: str, payload: bytes) -> list[bytes]:
        """Answer a query on our ``chain`` (sync) or ``state`` (status JSON) queryable."""
        parsed = self.keys.parse(key)
        if parsed is None or parsed[0] != self.robot:
            self._drop("query:unknown_key")
            return []
        topic = parsed[1]
        if topic == "state":
            return [json.dumps(self.documents.status_json(full=True)).encode()]
        if topic != "chain":
            self._drop("query:unexpected_topic")
            return []
        try:
            request = SyncRequest.decode(payload)
        except DecodeError as exc:
            self._drop("decode:sync_request", str(exc))
            return []
        if request.chain_id != self.genesis.genesis_hash:
            self._drop("query:wrong_chain")
            return []
        if request.requester != self.robot and not self.proximity.in_range(request.requester):
            self._drop("query:out_of_range")
            return []
        blocks = self.ledger.blocks_after_locator(request.locator, request.limit)
        return [encode_sync_reply(blocks)]

    def handle_reply(self, tag: str, payload: bytes) -> None:
        """One reply to our request ``tag`` (``sync:<peer>``)."""
        if not self.proximity.held_back(("reply", tag, payload)):
            self._handle_reply(tag, payload)

    def _handle_reply(self, tag: str, payload: bytes) -> None:
        kind, _, peer_text = tag.partition(":")
        if kind == "keyframes":
            self.odometry.handle_logged_keyframe(payload)
            return
        if kind != "sync" or not peer_text.isdigit():
            self._drop("reply:unknown_tag")
            return
        peer = int(peer_text)
        try:
            blocks = decode_sync_reply(
                payload, self.genesis.max_block_txs, self.genesis.max_tx_bytes
            )
        except DecodeError as exc:
            self._drop("decode:sync_reply", str(exc))
            return
        progressed = False
        for block in blocks:
            progressed |= self._import(block, relay=False)
        if progressed and len(blocks) > 0:
            # More may follow: ask again from our new head.
            self._sync_pending.discard(peer)
            self._request_sync(peer)

    def handle_reply_done(self, tag: str) -> None:
        """The reply stream of ``tag`` ended (or timed out)."""
        if not self.proximity.held_back(("done", tag)):
            self._handle_reply_done(tag)

    def _handle_reply_done(self, tag: str) -> None:
        kind, _, peer_text = tag.partition(":")
        if kind == "keyframes":
            self.odometry.logged_keyframes_done()
            return
        if kind == "sync" and peer_text.isdigit():
            self._sync_pending.discard(int(peer_text))

    def finish(self) -> None:
        """End of run: optimise once more, publish the final estimate and full status."""
        if self.finished:
            return
        self.ctx.finished = True
        if self.config.pgo_on_finish:
            self.local_map.publish_estimate(final=True)
        self.documents.publish_status(full=True)
        self._save_mempool()

    # -- swarm-wide topics -------------------------------------------------------------------------

    def _handle_swarm(self, topic: str, payload: bytes) -> None:
        if topic == "clock":
            msg = decode_broadcast(payload)
            if not isinstance(msg, ClockTick):
                self._drop("decode:clock", "not a clock tick")
                return
            if msg.t < self.now:
                self._drop("clock_backwards")
                return
            self.now = msg.t
            self.clock_seen = True
            if self.proximity.held:
                self._release_held()
            self._tick()
        elif topic == "proximity":
            msg = decode_broadcast(payload)
            if not isinstance(msg, ProximityGraph):
                self._drop("decode:proximity", "not a proximity graph")
                return
            for peer in self.proximity.update(msg):
                self._on_rendezvous(peer)
        elif topic == "control":
            self._handle_control(payload)
        # run / groundtruth are not for nodes

    def _handle_control(self, payload: bytes) -> None:
        if len(payload) > MAX_JSON_BYTES:
            self._drop("decode:control", "oversized")
            return
        try:
            data = json.loads(payload)
        except (ValueError, RecursionError):  # bad UTF-8 or JSON, huge integers, deep nesting
            self._drop("decode:control", "invalid JSON")
            return
        if isinstance(data, dict) and data.get("command") == "finish":
            self.finish()
        else:
            self._drop("decode:control", "unknown command")

    def _on_rendezvous(self, peer: int) -> None:
        """A robot came into range: share our head and mempool (mempool sync)."""
        if self.finished:
            return
        self._announce_head()
        pending = self.ledger.mempool_transactions()[: self.config.max_mempool_push]
        for tx in pending:
            self._publish("tx", tx.encode())

    # -- sensor ------------------------------------------------------------------------------------

    def _handle_sensor(self, payload: bytes) -> None:
        msg = decode_message(payload)
        if isinstance(msg, KeyframeMsg):
            self.odometry.on_keyframe(msg)
        elif isinstance(msg, LoopClosureMeasurement):
            self._on_measurement(msg)
        elif isinstance(msg, SceneObservation):
            pass  # the contract matches scenes by the measurement's own fields
        else:
            self._drop("sensor:unexpected_type")

    def _on_measurement(self, msg: LoopClosureMeasurement) -> None:
        if msg.sender != self.robot:
            self._drop("sensor:not_our_measurement")
            return
        proposal = msg.to_proposal()
        if self.config.attack is not None:
            proposal = self.config.attack.distort(proposal, self._attack_context())
        self._propose(proposal)

    def _propose(self, proposal: LoopClosureProposal) -> None:
        tx = self._submit(proposal)
        if tx is None:
            return
        self._save_mempool()
        if self.config.attack is not None:
            self._inject(self.config.attack.after_transaction(tx, self._attack_context()))

    def _submit(self, proposal: LoopClosureProposal) -> Transaction | None:
        """Sign ``proposal`` with the next nonce, admit it and gossip it (not persisted).

        When the mempool cannot take it yet (a stalled chain keeps our nonces more than the
        ledger's window ahead, or the mempool is full) it waits in our backlog, in nonce order,
        and goes out as the chain moves on (``_drain_backlog``): our own measurements exist
        nowhere else.
        """
        self._drain_backlog()
        tx = make_proposal_tx(self.genesis, self._seed, self.robot, self._nonce, proposal)
        if self._backlog or (verdict := self.ledger.add_transaction(tx)) in BACKLOG_VERDICTS:
            if len(self._backlog) >= MAX_BACKLOG:
                self._drop("own_tx:backlog_full")
                return None
            self._backlog.append(tx)
            self.counters["own_tx_backlogged"] += 1
        elif verdict != "accepted":
            self._drop(f"own_tx:{verdict}")
            return None
        else:
            self._publish("tx", tx.encode())
        self._nonce += 1
        return tx

    def _drain_backlog(self) -> bool:
        """Admit and gossip backlogged own transactions while the ledger takes them."""
        moved = False
        backlog = self._backlog
        while backlog:
            tx = backlog[0]
            verdict = self.ledger.add_transaction(tx)
            if verdict in BACKLOG_VERDICTS:
                break
            backlog.popleft()
            moved = True
            if verdict == "accepted":
                self._publish("tx", tx.encode())
            elif verdict != "duplicate":
                self._drop(f"own_tx:{verdict}")
        return moved

    def _save_mempool(self) -> None:
        """Persist the mempool and our backlog (own transactions survive a kill -9)."""
        if self._store is not None:
            self._store.save_mempool([*self.ledger.mempool_transactions(), *self._backlog])

    # -- attacks (node.attacks: a Byzantine node's hooks) ------------------------------------------

    def _attack_context(self) -> AttackContext:
        return AttackContext(
            self.robot,
            self.genesis,
            self._seed,
            self.ledger,
            self.rng,
            self.now,
            self._nonce,
            self._attack_memory,
            self.counters,
        )

    def _inject(self, injection: Injection) -> None:
        """Sign and send an attack's proposals, publish its raw payloads."""
        for proposal in injection.proposals:
            self._submit(proposal)
        if injection.proposals:
            self._save_mempool()
        for topic, payload in injection.payloads:
            self._publish(topic, payload)

    # -- gossip ------------------------------------------------------------------------------------

    def _handle_tx(self, payload: bytes) -> None:
        tx = Transaction.decode(payload, self.genesis.max_tx_bytes)
        verdict = self.ledger.add_transaction(tx)
        if verdict == "accepted":
            self.counters["tx_accepted"] += 1
            self._save_mempool()
            self._publish("tx", payload)  # relay to our own neighbours
        elif verdict != "duplicate":
            self._drop(f"tx:{verdict}")

    def _handle_block(self, source: int, payload: bytes) -> None:
        block = Block.decode(
            payload,
            max_txs=self.genesis.max_block_txs,
            max_tx_bytes=self.genesis.max_tx_bytes,
        )
        self._import(block, relay=True, source=source)

    def _import(self, block: Block, relay: bool, source: int | None = None) -> bool:
        """Import a block; persist and relay it when accepted. True when something changed."""
        result = self.ledger.import_block(block, self._now_ms())
        if result.status == INVALID:
            self._drop(f"block:{result.reason}", result.detail or "")
            return False
        if result.status == ORPHAN:
            self.counters["block_orphan"] += 1
            if source is not None:
                self._request_sync(source)
            return False
        if result.status == KNOWN:
            return False
        accepted = [block]
        for connected in result.connected:
            connected_block = self.ledger.block(connected.block_hash)
            if connected.accepted and connected.status != KNOWN and connected_block is not None:
                accepted.append(connected_block)
        for b in accepted:
            if self._store is not None:
                self._store.put_block(b)
        # A reorg may also come from the pooled orphans this block connected.
        for outcome in (result, *result.connected):
            if outcome.status == "reorg":
                self.counters["reorgs"] += 1
                depth = max(self.counters["reorg_depth_max"], outcome.depth)
                self.counters["reorg_depth_max"] = depth
        self.counters["blocks_imported"] += len(accepted)
        if self.finished:
            self.documents.publish_status(full=True)  # the final status follows late blocks
        if relay:
            for b in accepted:
                self._publish("block", b.encode())
        return True

    def _handle_head(self, source: int, payload: bytes) -> None:
        head = HeadAnnouncement.decode(payload)
        if head.chain_id != self.genesis.genesis_hash:
            self._drop("head:wrong_chain")
            return
        ours = self.ledger.head
        if self.ledger.block(head.head_hash) is None and (
            head.total_difficulty > ours.total_difficulty
            or (head.total_difficulty == ours.total_difficulty and head.head_hash < ours.hash)
        ):
            self._request_sync(source)
        self.relay.relay_to(source, dict(head.pose_graph))

    def _request_sync(self, peer: int) -> None:
        if peer in self._sync_pending or self.finished:
            return
        self._sync_pending.add(peer)
        request = SyncRequest(self.genesis.genesis_hash, self.robot, self.ledger.locator())
        self.outbox.append(
            Request(self.keys.robot(peer, "chain"), request.encode(), f"sync:{peer}")
        )
        self.counters["sync_requests"] += 1

    # -- scheduled work ----------------------------------------------------------------------------

    def _tick(self) -> None:
        if self.finished:
            return
        if self._backlog and self._drain_backlog():
            self._save_mempool()
        self._maybe_produce_block()
        s, c = self._schedule, self.config
        if self.now >= s.next_posegraph:
            s.next_posegraph = self.now + c.posegraph_interval_s
            self.odometry.sign_chunks()
        if self.now >= s.next_head:
            s.next_head = self.now + c.head_interval_s
            self._announce_head()
        if self.now >= s.next_full_status:
            s.next_full_status = self.now + c.full_status_interval_s
            s.next_status = self.now + c.status_interval_s
            self.documents.publish_status(full=True)
        elif self.now >= s.next_status:
            s.next_status = self.now + c.status_interval_s
            self.documents.publish_status(full=False)
        if self.now >= s.next_pgo:
            s.next_pgo = self.now + c.pgo_interval_s
            if self.now > 0:
                self.local_map.publish_estimate(final=False)

    def _now_ms(self) -> int:
        return self.ctx.now_ms()

    def _maybe_produce_block(self) -> None:
        attack = self.config.attack
        if attack is not None:
            self._inject(attack.before_block(self._attack_context()))
        due = self.ledger.next_block_time_ms(self.robot)
        now_ms = self._now_ms()
        if due is None or now_ms < due:
            return
        # A chain that stalled (signer limit, partition) resumes at the current time, never
        # with a back-dated timestamp: block times are when blocks were made.
        block = self.ledger.build_block(self.robot, self._seed, max(due, now_ms))
        if block is None:
            return
        plan = BlockPlan(keep=(block,))
        if attack is not None:
            plan = attack.produce(block, self._attack_context())
        for kept in plan.keep:
            if self._import(kept, relay=False):
                self.counters["blocks_produced"] += 1
                self._publish("block", kept.encode())
        for forged in plan.forged:
            self._publish("block", forged.encode())

    def _announce_head(self) -> None:
        head = self.ledger.head
        announcement = HeadAnnouncement(
            self.genesis.genesis_hash,
            self.robot,
            head.height,
            head.hash,
            head.total_difficulty,
            pose_graph_summary(self.pose_graph),
        )
        self._publish("head", announcement.encode())

    # -- maps and documents (``LocalMap``, ``Documents``) -----------------------------------------

    def usable_loop_closures(self, mode: Mode | None = None) -> list[LoopClosureProposal]:
        """``LocalMap.usable_loop_closures``: the loop closures ``mode`` lets into the map."""
        return self.local_map.usable_loop_closures(mode)

    def optimise_map(self, mode: Mode | None = None) -> tuple[MapEstimate, list[LoopClosureEdge]]:
        """``LocalMap.optimise_map``: this node's map as ``mode`` would optimise it."""
        return self.local_map.optimise_map(mode)

    def estimate_json(
        self,
        estimate: MapEstimate,
        edges: list[LoopClosureEdge],
        mode: Mode | None = None,
        final: bool = False,
    ) -> dict[str, Any]:
        """``Documents.estimate_json``: the ``estimate`` document of an ``optimise_map``."""
        return self.documents.estimate_json(estimate, edges, mode, final)

    def status_json(self, full: bool) -> dict[str, Any]:
        """``Documents.status_json``: the status published on ``status``, served on ``state``."""
        return self.documents.status_json(full)

    @property
    def latest_estimate_json(self) -> dict[str, Any] | None:
        """The estimate document published last (``None`` before the first optimisation)."""
        return self.local_map.latest_estimate_json

    # -- helpers -----------------------------------------------------------------------------------

    def _publish(self, topic: str, payload: bytes) -> None:
        self.ctx.publish(topic, payload)

    def _drop(self, reason: str, detail: str = "") -> None:
        self.ctx.drop(reason, detail)
