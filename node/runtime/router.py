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
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from contracts import LoopClosureProposal
from contracts.se2 import Pose2, se2_between, se2_compose, se2_exp, se2_inverse, se2_log
from node import crypto
from node.attacks import AttackContext, BlockPlan, Injection
from node.block import Block
from node.errors import DecodeError, NodeError, StoreCorrupted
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
    encode_keyframe_request,
)
from node.runtime.actions import Action, Request
from node.runtime.config import Mode, NodeConfig
from node.runtime.context import NodeContext
from node.runtime.documents import Documents
from node.runtime.local_map import LocalMap
from node.runtime.ports import NodeStore, Optimiser
from node.runtime.pose_graph_relay import pose_graph_summary
from node.runtime.proximity import Proximity
from node.transaction import Transaction, make_proposal_tx
from node.wire import (
    MAX_CHUNK_KEYFRAMES,
    HeadAnnouncement,
    OdometryEntry,
    PoseGraphChunk,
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


@dataclass
class _OwnOdometry:
    """This robot's keyframes as received from its sensor, and what was already signed."""

    entries: dict[int, OdometryEntry] = field(default_factory=dict)
    signed_upto: int = 1  # keyframe 0 is the origin and never travels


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
        self._own = _OwnOdometry()
        self._chunks: dict[int, dict[int, PoseGraphChunk]] = {}
        self._relayed: dict[int, tuple[float, int]] = {}  # owner -> (time, from)
        self._gap_anchors: dict[int, Pose2] = {}  # own keyframe after a gap -> its pose
        self._keyframes_asked = False
        self._keyframes_got = 0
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
            self._restore_own_odometry(store)
            if self.pose_graph.num_pending(self.robot) > 0:
                self._request_missed_keyframes()  # a gap left by an earlier crash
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
            self._handle_chunk(payload)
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
            self._handle_logged_keyframe(payload)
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
            self._logged_keyframes_done()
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
            self._on_keyframe(msg)
        elif isinstance(msg, LoopClosureMeasurement):
            self._on_measurement(msg)
        elif isinstance(msg, SceneObservation):
            pass  # the contract matches scenes by the measurement's own fields
        else:
            self._drop("sensor:unexpected_type")

    def _on_keyframe(self, msg: KeyframeMsg, from_log: bool = False) -> None:
        if msg.robot != self.robot:
            self._drop("sensor:wrong_robot")
            return
        if msg.keyframe == 0:
            return
        gap = msg.keyframe > 1 and msg.keyframe - 1 not in self._own.entries
        entry: OdometryEntry = (msg.odometry, msg.covariance)
        try:
            self.pose_graph.add_keyframe(self.robot, msg.keyframe, msg.odometry, msg.covariance)
        except ValueError as exc:
            self._drop("sensor:bad_keyframe", str(exc))
            return
        self._own.entries[msg.keyframe] = entry
        if self._store is not None:
            # Our own odometry exists nowhere else: persist it before anything is built on it.
            self._store.put_odometry(msg.keyframe, msg.odometry, msg.covariance)
        if gap and not from_log:
            # Keyframes published while we were down: ask our sensor's log for them.
            self._gap_anchors[msg.keyframe] = msg.pose
            self._request_missed_keyframes()

    # -- own keyframes missed while down (simulator.keyframe_log) ----------------------------------

    def _request_missed_keyframes(self) -> None:
        """Ask ``robot/<us>/keyframes`` for our keyframes from the end of our contiguous chain."""
        if self._keyframes_asked or self.finished:
            return
        self._keyframes_asked, self._keyframes_got = True, 0
        first = self.pose_graph.num_keyframes(self.robot)
        key = self.keys.robot(self.robot, "keyframes")
        self.outbox.append(Request(key, encode_keyframe_request(first), "keyframes:log"))
        self.counters["keyframe_requests"] += 1

    def _handle_logged_keyframe(self, payload: bytes) -> None:
        try:
            msg = decode_message(payload)
        except DecodeError as exc:
            self._drop("keyframes:decode", str(exc))
            return
        if not isinstance(msg, KeyframeMsg) or msg.robot != self.robot:
            self._drop("keyframes:unexpected")
            return
        if msg.keyframe == 0 or msg.keyframe in self._own.entries:
            return
        self._keyframes_got += 1
        self.counters["keyframes_recovered"] += 1
        self._on_keyframe(msg, from_log=True)

    def _logged_keyframes_done(self) -> None:
        """The log's reply ended: ask for more while it gives some, else bridge what is left."""
        self._keyframes_asked = False
        if self.pose_graph.num_pending(self.robot) == 0:
            self._gap_anchors.clear()
            return
        if self._keyframes_got > 0:
            self._request_missed_keyframes()  # a capped reply: the rest follows
        else:
            self._bridge_odometry_gaps()

    def _bridge_odometry_gaps(self) -> None:
        """Fill, with a guess, the keyframes nobody could give us back (no sensor log).

        With our chain contiguous up to keyframe ``j`` and keyframe ``k > j + 1`` received
        with its dead-reckoned pose ``P_k`` (the odometer's motion is known though its
        keyframes were not seen), the motion ``B = inv(P_j) * P_k * inv(u_k)`` is split into
        ``k - 1 - j`` equal steps ``Exp(Log(B) / m)``, each with ``u_k``'s covariance: the map
        stays one chain instead of stopping at the gap forever.
        """
        own, robot, graph = self._own, self.robot, self.pose_graph
        while graph.num_pending(robot) > 0:
            last = graph.num_keyframes(robot) - 1
            anchors = [kf for kf in self._gap_anchors if kf > last + 1]
            if not anchors:
                self.counters["odometry_gaps_unbridged"] += 1
                return
            k = min(anchors)
            odometry, covariance = own.entries[k]
            before_k = se2_compose(self._gap_anchors.pop(k), se2_inverse(odometry))
            motion = se2_between(graph.dead_reckoning_pose(robot, last), before_k)
            missing = k - 1 - last
            vx, vy, w = se2_log(motion)
            step = se2_exp((vx / missing, vy / missing, w / missing))
            for keyframe in range(last + 1, k):
                graph.add_keyframe(robot, keyframe, step, covariance)
                own.entries[keyframe] = (step, covariance)
                if self._store is not None:
                    self._store.put_odometry(keyframe, step, covariance)
            self.counters["odometry_keyframes_bridged"] += missing
            log.info("robot %d: bridged keyframes %d..%d (no sensor log)", robot, last + 1, k - 1)

    def _restore_own_odometry(self, store: NodeStore) -> None:
        """Reload our own signed chunks and keyframes after a restart.

        Other robots' chunks are not stored: neighbours relay them again when our head
        announcements show we lack them. A stored chunk that fails its signature means the
        store was tampered with: ``StoreCorrupted``.
        """
        own = self._own
        key = self.genesis.public_key(self.robot)
        for data in store.load_chunks():
            try:
                chunk = PoseGraphChunk.decode(data)
            except DecodeError as exc:
                raise StoreCorrupted(f"{store.path}: undecodable pose-graph chunk: {exc}") from exc
            if chunk.owner != self.robot or key is None or not chunk.verify(key):
                raise StoreCorrupted(f"{store.path}: pose-graph chunk not signed by this robot")
            self._chunks.setdefault(self.robot, {})[chunk.first_keyframe] = chunk
            for offset, entry in enumerate(chunk.entries):
                own.entries[chunk.first_keyframe + offset] = entry
            own.signed_upto = max(own.signed_upto, chunk.first_keyframe + len(chunk.entries))
        for keyframe, entry in store.load_odometry().items():
            own.entries.setdefault(keyframe, entry)
        for keyframe in sorted(own.entries):
            odometry, covariance = own.entries[keyframe]
            try:
                self.pose_graph.add_keyframe(self.robot, keyframe, odometry, covariance)
            except ValueError as exc:
                raise StoreCorrupted(f"{store.path}: stored keyframe {keyframe}: {exc}") from exc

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
        self._relay_pose_graphs(source, dict(head.pose_graph))

    def _request_sync(self, peer: int) -> None:
        if peer in self._sync_pending or self.finished:
            return
        self._sync_pending.add(peer)
        request = SyncRequest(self.genesis.genesis_hash, self.robot, self.ledger.locator())
        self.outbox.append(
            Request(self.keys.robot(peer, "chain"), request.encode(), f"sync:{peer}")
        )
        self.counters["sync_requests"] += 1

    # -- pose-graph sharing ------------------------------------------------------------------------

    def _handle_chunk(self, payload: bytes) -> None:
        chunk = PoseGraphChunk.decode(payload)
        if chunk.chain_id != self.genesis.genesis_hash:
            self._drop("posegraph:wrong_chain")
            return
        if chunk.owner == self.robot:
            return
        key = self.genesis.public_key(chunk.owner)
        if key is None:
            self._drop("posegraph:unknown_owner")
            return
        held = self._chunks.setdefault(chunk.owner, {})
        if chunk.first_keyframe in held:
            return
        if not chunk.verify(key):
            self._drop("posegraph:bad_signature")
            return
        held[chunk.first_keyframe] = chunk
        self.pose_graph.add_robot(chunk.owner)
        for offset, (odometry, covariance) in enumerate(chunk.entries):
            try:
                self.pose_graph.add_keyframe(
                    chunk.owner, chunk.first_keyframe + offset, odometry, covariance
                )
            except ValueError as exc:
                self._drop("posegraph:bad_keyframe", str(exc))
                return
        self.counters["posegraph_chunks"] += 1

    def _sign_own_chunks(self) -> None:
        """Sign the new keyframes of our own odometry as chunks and publish them."""
        own = self._own
        start = own.signed_upto
        while start in own.entries:
            entries: list[OdometryEntry] = []
            kf = start
            while kf in own.entries and len(entries) < MAX_CHUNK_KEYFRAMES:
                entries.append(own.entries[kf])
                kf += 1
            chunk = PoseGraphChunk(
                self.genesis.genesis_hash, self.robot, start, tuple(entries)
            ).signed(self._seed)
            self._chunks.setdefault(self.robot, {})[start] = chunk
            if self._store is not None:
                self._store.put_chunk(self.robot, start, chunk.encode())
            self._publish("posegraph", chunk.encode())
            start = kf
        own.signed_upto = start

    def _relay_pose_graphs(self, peer: int, peer_counts: dict[int, int]) -> None:
        """Publish the chunks a neighbour lacks, at most once per owner per cooldown."""
        for owner, chunks in sorted(self._chunks.items()):
            if owner == peer:
                continue
            have = self.pose_graph.num_keyframes(owner)
            theirs = peer_counts.get(owner, 1)
            if theirs >= have:
                continue
            # A publication reaches every neighbour at once, so the cooldown is per owner: it
            # spares what the last relay sent (chunks ending beyond its ``theirs``) but not
            # older chunks a further-behind neighbour lacks (a restarted node, say).
            last = self._relayed.get(owner)
            sent_above: int | None = None
            if last is not None and self.now - last[0] < self.config.relay_cooldown_s:
                if theirs >= last[1]:
                    continue
                sent_above = last[1]
                self._relayed[owner] = (last[0], theirs)
            else:
                self._relayed[owner] = (self.now, theirs)
            for first in sorted(chunks):
                chunk = chunks[first]
                end = first + len(chunk.entries)
                if end > theirs and (sent_above is None or end <= sent_above):
                    self._publish("posegraph", chunk.encode())
                    self.counters["posegraph_relayed"] += 1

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
            self._sign_own_chunks()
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
