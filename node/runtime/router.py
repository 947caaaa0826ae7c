"""``NodeRuntime``: the thin router and scheduler of one robot's node.

It routes each input to the component that owns that job and schedules the periodic work on
the simulator's clock; the components (this package's other modules) hold all the state, all
of it in one ``NodeContext`` and the objects below, touched only by the runtime loop. It never
touches a socket, a clock or a thread: the driver (``node.service`` over Zenoh, or
``bftslam.inprocess`` on the in-memory bus) feeds it events and executes what it asks for.

Inputs::

    handle(key, payload)          a publication (sensor, clock, proximity, gossip, control)
    handle_query(key, payload)    a query on our ``chain`` or ``state`` queryable -> replies
    handle_reply(tag, payload)    one reply to a request we made; handle_reply_done(tag)
    finish()                      end of run: final optimisation and status

Outputs: ``drain()`` returns the queued ``Publish``, ``Request`` and ``Listen`` actions.

Authentication: what the simulator plays (``clock``, ``proximity``, ``control``, our ``sensor``,
replies of our keyframe log) is opened with ``NodeContext.sealed`` (``node.sealed``): anything
unsigned, signed by another key or badly signed is dropped and counted as
``dropped:auth:<topic>:<reason>``. Peers' gossip carries its own signatures (transactions,
blocks, chunks), checked where it is handled. Ranges are validated at this edge: a clock tick
must move forward by at most ``NodeConfig.max_clock_step_s`` after the first, unless the next
sealed tick confirms the jump (a node cut off from the simulator for longer than one step
catches up; one stray far-future tick is dropped); a proximity graph older than the latest is
stale.

Routing: swarm topics (``clock``, ``proximity``, ``control``) are handled here; our own
``sensor`` goes to ``OwnOdometry`` (keyframes) and ``Proposer`` (measurements); a peer's
``tx``/``block``/``head`` to ``ChainGossip`` and its ``posegraph`` chunks to
``PoseGraphRelay``, only while the latest proximity graph says the peer is in range (radio
range in the field; the robot id in a gossip key is the publishing robot), and after the hold
of a ``delay`` fault (``Proximity``, ``node.ingress``). Replies tagged ``sync:<peer>`` go to
``ChainGossip``, ``keyframes:log`` to ``OwnOdometry``.

Scheduling (``_tick``, on every ``ClockTick``): the rendezvous exchange with peers that came
into range since the last tick (``ChainGossip.on_rendezvous``), the own-transaction backlog
retried, evidence of the equivocations seen put on chain, block production, then what
``Schedule`` says is due: own chunks signed, a head announcement, a status, the map optimised
and published.
"""

from __future__ import annotations

import functools
import json
from typing import Any

from contracts import LoopClosureProposal
from node import crypto
from node.errors import DecodeError, NodeError, Unauthenticated
from node.genesis import Genesis
from node.ledger import Ledger
from node.mapping.estimate import MapEstimate
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from node.messages import (
    ClockTick,
    ControlCommand,
    KeyframeMsg,
    LoopClosureMeasurement,
    Message,
    ProximityGraph,
    SceneObservation,
    decode_message,
)
from node.runtime.actions import Action
from node.runtime.chain import SYNC_TAG, ChainGossip
from node.runtime.config import Mode, NodeConfig
from node.runtime.context import NodeContext
from node.runtime.documents import Documents
from node.runtime.local_map import LocalMap
from node.runtime.own_odometry import OwnOdometry
from node.runtime.ports import NodeStore, Optimiser
from node.runtime.pose_graph_relay import PoseGraphRelay
from node.runtime.proposer import OwnBacklog, Proposer
from node.runtime.proximity import Proximity
from node.runtime.schedule import Schedule

GOSSIP_TOPICS = ("tx", "block", "head", "posegraph")
"""The topics of a peer's gossip that a node receives (``_handle_peer``)."""

MAX_JSON_BYTES = 1 << 16
"""Largest ``control`` message accepted."""


def decode_broadcast(payload: bytes) -> Message:
    """``decode_message`` of a verified broadcast body (clock, proximity), memoised on the bytes.

    Every node of a process (the in-process swarm, or a host running several nodes) receives the
    same tick; messages are frozen, so one decoding serves them all. Errors are not memoised.
    """
    if isinstance(payload, bytes):
        return _decode_broadcast_bytes(payload)
    return decode_message(payload)


@functools.lru_cache(maxsize=16)
def _decode_broadcast_bytes(payload: bytes) -> Message:
    return decode_message(payload)


class NodeRuntime:
    """The state machine of one robot node (see module docstring).

    ``store`` (``NodeStore``; ``None``: nothing persists) is where the ledger, mempool and own
    odometry are reloaded from and written to; ``optimiser`` (``Optimiser``, e.g.
    ``node.mapping.pgo.optimise``) is the driver's choice. Raises ``NodeError`` when ``seed``
    is not the genesis key of ``config.robot``, ``StoreCorrupted`` on a tampered store.
    """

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
        # The context's objects, never replaced, under the runtime's own names.
        self.config, self.robot, self.genesis, self.keys = config, ctx.robot, genesis, ctx.keys
        self.ledger, self.counters = ledger, ctx.counters
        self.clock_seen = False
        self.clock_jump_to: float | None = None
        """The time of the last tick dropped as a jump: a next tick within one step after it
        confirms the jump (the node was cut off, not lied to) and is taken."""
        self.proximity_t = -1.0  # time of the latest proximity graph taken
        self.pose_graph = PoseGraph()
        self.pose_graph.add_robot(config.robot)
        self.proximity = Proximity(ctx)
        self.documents = Documents(ctx, self.proximity, self.pose_graph)
        self.local_map = LocalMap(ctx, self.pose_graph, optimiser, self.documents)
        self.relay = PoseGraphRelay(ctx, self.pose_graph)
        self.odometry = OwnOdometry(ctx, self.pose_graph, self.relay)
        self.backlog = OwnBacklog(ctx)
        self.chain = ChainGossip(
            ctx, self.proximity, self.pose_graph, self.documents, self.backlog.save_mempool
        )
        if store is not None:
            self.backlog.load(store)
            self.odometry.restore(store)
        self.proposer = Proposer(
            ctx, self.backlog, self.chain, own_odometry=lambda: self.odometry.own.entries
        )
        self._schedule = Schedule(config)
        self._arrived: set[int] = set()
        """Peers that came into range since the last clock tick (``_meet_arrived``)."""

    # -- the context's changing state, as the runtime's own attributes ---------------------------

    @property
    def outbox(self) -> list[Action]:
        """The actions queued since the last ``drain``."""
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
    def latest_estimate_json(self) -> dict[str, Any] | None:
        """The estimate document published last (``None`` before the first optimisation)."""
        return self.local_map.latest_estimate_json

    # -- driver interface ------------------------------------------------------------------------

    def drain(self) -> list[Action]:
        """Return and clear the queued actions."""
        ctx = self.ctx
        actions, ctx.outbox = ctx.outbox, []
        return actions

    def subscriptions(self) -> list[str]:
        """Key expressions the driver must subscribe to for this node, for the whole run.

        With the proximity filter on, peers' gossip is not among them: the runtime asks for it
        peer by peer (``Listen`` actions, ``peer_subscriptions``); with it off, every robot's.
        """
        k = self.keys
        static = [
            k.swarm_topic("clock"),
            k.swarm_topic("proximity"),
            k.swarm_topic("control"),
            k.robot(self.robot, "sensor"),
        ]
        if self.config.proximity_filter:
            return static
        return static + [k.all_robots(topic) for topic in GOSSIP_TOPICS]

    def peer_subscriptions(self, peer: int) -> list[str]:
        """The keys of ``peer``'s gossip, subscribed to while it is our neighbour (``Listen``)."""
        return [self.keys.robot(peer, topic) for topic in GOSSIP_TOPICS]

    def queryables(self) -> list[str]:
        """Keys the driver must serve for this node."""
        return [self.keys.robot(self.robot, "chain"), self.keys.robot(self.robot, "state")]

    def announce(self) -> None:
        """Publish our head and a full status now (at start-up: tells the swarm we are up)."""
        self.chain.announce_head()
        self.documents.publish_status(full=True)

    def handle(self, key: str, payload: bytes) -> None:
        """Process one publication; never raises on bad input (it is counted and dropped)."""
        ctx = self.ctx
        parsed = ctx.keys.parse(key)
        if parsed is None:
            ctx.drop("unknown_key")
            return
        source, topic = parsed
        try:
            if source is None:
                self._handle_swarm(key, topic, payload)
            elif source == ctx.robot:
                if topic == "sensor":
                    self._handle_sensor(key, payload)
                # our own gossip echoed back: nothing to do
            elif not self.proximity.in_range(source):
                ctx.drop("out_of_range")
            elif not self.proximity.held_back(("sample", source, topic, payload)):
                self._handle_peer(source, topic, payload)
        except Unauthenticated as exc:
            ctx.drop(f"auth:{topic}:{exc.reason}", exc.detail)
        except DecodeError as exc:
            ctx.drop(f"decode:{topic}", str(exc))

    def handle_query(self, key: str, payload: bytes) -> list[bytes]:
        """Answer a query on our ``chain`` (sync) or ``state`` (status JSON) queryable."""
        ctx = self.ctx
        parsed = ctx.keys.parse(key)
        if parsed is None or parsed[0] != ctx.robot:
            ctx.drop("query:unknown_key")
            return []
        topic = parsed[1]
        if topic == "state":
            return [json.dumps(self.documents.status_json(full=True)).encode()]
        if topic != "chain":
            ctx.drop("query:unexpected_topic")
            return []
        return self.chain.serve_sync(payload)

    def handle_reply(self, tag: str, payload: bytes) -> None:
        """One reply to our request ``tag`` (``sync:<peer>`` or ``keyframes:log``)."""
        if not self.proximity.held_back(("reply", tag, payload)):
            self._handle_reply(tag, payload)

    def handle_reply_done(self, tag: str) -> None:
        """The reply stream of ``tag`` ended (or timed out)."""
        if not self.proximity.held_back(("done", tag)):
            self._handle_reply_done(tag)

    def finish(self) -> None:
        """End of run: optimise once more, publish the final estimate and full status."""
        if self.finished:
            return
        self.ctx.finished = True
        if self.config.pgo_on_finish:
            self.local_map.publish_estimate(final=True)
        self.documents.publish_status(full=True)
        self.backlog.save_mempool()

    # -- maps and documents (``LocalMap``, ``Documents``) ----------------------------------------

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

    # -- routing ---------------------------------------------------------------------------------

    def _handle_peer(self, source: int, topic: str, payload: bytes) -> None:
        """A publication of robot ``source`` in range (``DecodeError`` on bad input)."""
        if topic == "tx":
            self.chain.handle_tx(payload)
        elif topic == "block":
            self.chain.handle_block(source, payload)
        elif topic == "head":
            head = self.chain.handle_head(source, payload)
            if head is not None:
                self.relay.relay_to(source, dict(head.pose_graph))
        elif topic == "posegraph":
            self.relay.handle_chunk(payload)
        else:
            self.ctx.drop(f"unexpected_topic:{topic}")

    def _handle_reply(self, tag: str, payload: bytes) -> None:
        kind, _, peer_text = tag.partition(":")
        if kind == "keyframes":
            ctx = self.ctx
            key = ctx.keys.robot(ctx.robot, "keyframes")
            try:
                msg = ctx.sealed.open(key, payload)
            except Unauthenticated as exc:
                ctx.drop(f"auth:keyframes:{exc.reason}", exc.detail)
                return
            except DecodeError as exc:
                ctx.drop("keyframes:decode", str(exc))
                return
            self.odometry.handle_logged_keyframe(msg)
            return
        if kind != SYNC_TAG or not peer_text.isdigit():
            self.ctx.drop("reply:unknown_tag")
            return
        self.chain.handle_sync_reply(int(peer_text), payload)

    def _handle_reply_done(self, tag: str) -> None:
        kind, _, peer_text = tag.partition(":")
        if kind == "keyframes":
            self.odometry.logged_keyframes_done()
            return
        if kind == SYNC_TAG and peer_text.isdigit():
            self.chain.sync_done(int(peer_text))

    def _release_held(self) -> None:
        """Handle the held deliveries that are due, in arrival order."""
        for delivery in self.proximity.due():
            kind = delivery[0]
            if kind == "sample":
                _, source, topic, payload = delivery
                try:
                    self._handle_peer(source, topic, payload)
                except DecodeError as exc:
                    self.ctx.drop(f"decode:{topic}", str(exc))
            elif kind == "reply":
                self._handle_reply(delivery[1], delivery[2])
            else:
                self._handle_reply_done(delivery[1])

    def _handle_swarm(self, key: str, topic: str, payload: bytes) -> None:
        """A swarm topic: the simulator's seal is checked first (``Unauthenticated``)."""
        ctx = self.ctx
        if topic not in ("clock", "proximity", "control"):
            return  # run / groundtruth are not for nodes
        body = ctx.sealed.body(key, payload)
        if topic == "clock":
            msg = decode_broadcast(body)
            if not isinstance(msg, ClockTick):
                ctx.drop("decode:clock", "not a clock tick")
                return
            if msg.t < ctx.now:
                ctx.drop("clock_backwards")
                return
            step = ctx.config.max_clock_step_s
            if self.clock_seen and msg.t - ctx.now > step:
                jump_to = self.clock_jump_to
                if jump_to is None or not jump_to <= msg.t <= jump_to + step:
                    self.clock_jump_to = msg.t
                    ctx.drop("clock_jump", f"from {ctx.now:.1f} s to {msg.t:.6g} s")
                    return
            self.clock_jump_to = None
            ctx.now = msg.t
            self.clock_seen = True
            if self.proximity.held:
                self._release_held()
            if self._arrived:
                self._meet_arrived()
            self._tick()
        elif topic == "proximity":
            msg = decode_broadcast(body)
            if not isinstance(msg, ProximityGraph):
                ctx.drop("decode:proximity", "not a proximity graph")
                return
            if msg.t < self.proximity_t:
                ctx.drop("proximity_stale")
                return
            self.proximity_t = msg.t
            self._arrived.update(self.proximity.update(msg))
        else:
            msg = decode_message(body, MAX_JSON_BYTES)
            if not isinstance(msg, ControlCommand):
                ctx.drop("decode:control", "not a control command")
                return
            if msg.command == "finish":
                self.finish()

    def _meet_arrived(self) -> None:
        """The rendezvous exchange with the peers that came into range since the last tick
        (and are still in range): one tick late, so that each of them has heard the same
        proximity graph and subscribed to our gossip before we push our head and mempool."""
        arrived, self._arrived = self._arrived, set()
        for peer in sorted(arrived):
            if peer in self.proximity.neighbours:
                self.chain.on_rendezvous(peer)

    def _handle_sensor(self, key: str, payload: bytes) -> None:
        msg = self.ctx.sealed.open(key, payload)
        if isinstance(msg, KeyframeMsg):
            self.odometry.on_keyframe(msg)
        elif isinstance(msg, LoopClosureMeasurement):
            self.proposer.on_measurement(msg)
        elif isinstance(msg, SceneObservation):
            pass  # the contract matches scenes by the measurement's own fields
        else:
            self.ctx.drop("sensor:unexpected_type")

    # -- scheduled work --------------------------------------------------------------------------

    def _tick(self) -> None:
        ctx = self.ctx
        if ctx.finished:
            return
        self.backlog.retry()
        self.proposer.report_equivocations()
        self.proposer.produce_block()
        due = self._schedule.due(ctx.now)
        if due.sign_chunks:
            self.odometry.sign_chunks()
            self.proposer.commit_odometry()
        if due.announce_head:
            self.chain.announce_head()
        if due.status is not None:
            self.documents.publish_status(full=due.status)
        if due.optimise and ctx.now > 0:
            self.local_map.publish_estimate(final=False)
