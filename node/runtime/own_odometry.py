"""This robot's own odometry: keyframes from its sensor, gaps, restore, signed chunks.

Our own odometry exists nowhere else, so each keyframe is persisted (``NodeStore.put_odometry``)
before anything is built on it. Inputs: ``KeyframeMsg`` from ``robot/<us>/sensor``
(``on_keyframe``), replies of the sensor's keyframe log (``simulator.keyframe_log``:
``handle_logged_keyframe``, then ``logged_keyframes_done``), the store at start-up
(``restore``) and the scheduler (``sign_chunks``). Outputs: keyframes added to the pose graph;
a ``Request`` on ``robot/<us>/keyframes`` (tag ``keyframes:log``) for keyframes published while
this node was down; the keyframes nobody could give back, bridged from the next one's
dead-reckoned pose; signed ``PoseGraphChunk``s, stored, published on ``robot/<us>/posegraph``
and handed to the relay.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from contracts.se2 import Pose2, se2_between, se2_compose, se2_exp, se2_inverse, se2_log
from node.errors import DecodeError, StoreCorrupted
from node.mapping.pose_graph import PoseGraph
from node.messages import KeyframeMsg, Message, encode_keyframe_request
from node.runtime.context import NodeContext
from node.runtime.ports import NodeStore
from node.runtime.pose_graph_relay import PoseGraphRelay
from node.wire import MAX_CHUNK_KEYFRAMES, OdometryEntry, PoseGraphChunk

log = logging.getLogger("bftslam.node")

MAX_KEYFRAME_GAP = 4096
"""Keyframes our sensor may skip beyond the end of our chain (about four hours of keyframes
missed while down); a keyframe further ahead is refused (``sensor:keyframe_gap``), so a bridge
never writes more than this many rows."""

KEYFRAME_LOG_TAG = "keyframes:log"
"""Tag of our requests to the sensor's keyframe log (``NodeRuntime.handle_reply`` routes
replies whose tag starts with ``keyframes``)."""


@dataclass
class OwnKeyframes:
    """This robot's keyframes as received from its sensor, and what was already signed."""

    entries: dict[int, OdometryEntry] = field(default_factory=dict)
    signed_upto: int = 1  # keyframe 0 is the origin and never travels


class OwnOdometry:
    """Keeps our own odometry chain whole, durable and signed."""

    def __init__(self, ctx: NodeContext, pose_graph: PoseGraph, relay: PoseGraphRelay) -> None:
        self._ctx = ctx
        self._pose_graph = pose_graph
        self._relay = relay
        self.own = OwnKeyframes()
        self._gap_anchors: dict[int, Pose2] = {}  # own keyframe after a gap -> its pose
        self._keyframes_asked = False
        self._keyframes_got = 0

    def on_keyframe(self, msg: KeyframeMsg, from_log: bool = False) -> None:
        """One of our keyframes, from the sensor or (``from_log``) from its log."""
        ctx = self._ctx
        if msg.robot != ctx.robot:
            ctx.drop("sensor:wrong_robot")
            return
        if msg.keyframe == 0:
            return
        if msg.keyframe - self._pose_graph.num_keyframes(ctx.robot) > MAX_KEYFRAME_GAP:
            ctx.drop("sensor:keyframe_gap", f"keyframe {msg.keyframe}")
            return
        gap = msg.keyframe > 1 and msg.keyframe - 1 not in self.own.entries
        entry: OdometryEntry = (msg.odometry, msg.covariance)
        try:
            self._pose_graph.add_keyframe(ctx.robot, msg.keyframe, msg.odometry, msg.covariance)
        except ValueError as exc:
            ctx.drop("sensor:bad_keyframe", str(exc))
            return
        self.own.entries[msg.keyframe] = entry
        if ctx.store is not None:
            # Our own odometry exists nowhere else: persist it before anything is built on it.
            ctx.store.put_odometry(msg.keyframe, msg.odometry, msg.covariance)
        if gap and not from_log:
            # Keyframes published while we were down: ask our sensor's log for them.
            self._gap_anchors[msg.keyframe] = msg.pose
            self.request_missed_keyframes()

    # -- own keyframes missed while down (simulator.keyframe_log) ----------------------------------

    def request_missed_keyframes(self) -> None:
        """Ask ``robot/<us>/keyframes`` for our keyframes from the end of our contiguous chain."""
        ctx = self._ctx
        if self._keyframes_asked or ctx.finished:
            return
        self._keyframes_asked, self._keyframes_got = True, 0
        first = self._pose_graph.num_keyframes(ctx.robot)
        key = ctx.keys.robot(ctx.robot, "keyframes")
        ctx.request(key, encode_keyframe_request(first), KEYFRAME_LOG_TAG)
        ctx.counters["keyframe_requests"] += 1

    def handle_logged_keyframe(self, msg: Message) -> None:
        """One reply of the keyframe log, its seal verified (``NodeRuntime``)."""
        ctx = self._ctx
        if not isinstance(msg, KeyframeMsg) or msg.robot != ctx.robot:
            ctx.drop("keyframes:unexpected")
            return
        if msg.keyframe == 0 or msg.keyframe in self.own.entries:
            return
        self._keyframes_got += 1
        ctx.counters["keyframes_recovered"] += 1
        self.on_keyframe(msg, from_log=True)

    def logged_keyframes_done(self) -> None:
        """The log's reply ended: ask for more while it gives some, else bridge what is left."""
        self._keyframes_asked = False
        if self._pose_graph.num_pending(self._ctx.robot) == 0:
            self._gap_anchors.clear()
            return
        if self._keyframes_got > 0:
            self.request_missed_keyframes()  # a capped reply: the rest follows
        else:
            self.bridge_gaps()

    def bridge_gaps(self) -> None:
        """Fill, with a guess, the keyframes nobody could give us back (no sensor log).

        With our chain contiguous up to keyframe ``j`` and keyframe ``k > j + 1`` received
        with its dead-reckoned pose ``P_k`` (the odometer's motion is known though its
        keyframes were not seen), the motion ``B = inv(P_j) * P_k * inv(u_k)`` is split into
        ``k - 1 - j`` equal steps ``Exp(Log(B) / m)``, each with ``u_k``'s covariance: the map
        stays one chain instead of stopping at the gap forever.
        """
        ctx = self._ctx
        own, robot, graph = self.own, ctx.robot, self._pose_graph
        while graph.num_pending(robot) > 0:
            last = graph.num_keyframes(robot) - 1
            anchors = [kf for kf in self._gap_anchors if kf > last + 1]
            if not anchors:
                ctx.counters["odometry_gaps_unbridged"] += 1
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
                if ctx.store is not None:
                    ctx.store.put_odometry(keyframe, step, covariance)
            ctx.counters["odometry_keyframes_bridged"] += missing
            log.info("robot %d: bridged keyframes %d..%d (no sensor log)", robot, last + 1, k - 1)

    # -- restart ---------------------------------------------------------------------------------

    def restore(self, store: NodeStore) -> None:
        """Reload our own signed chunks and keyframes after a restart; ask the sensor's log for
        any gap an earlier crash left.

        Other robots' chunks are not stored: neighbours relay them again when our head
        announcements show we lack them. A stored chunk that fails its signature means the
        store was tampered with: ``StoreCorrupted``.
        """
        ctx, own = self._ctx, self.own
        key = ctx.genesis.public_key(ctx.robot)
        for data in store.load_chunks():
            try:
                chunk = PoseGraphChunk.decode(data)
            except DecodeError as exc:
                raise StoreCorrupted(f"{store.path}: undecodable pose-graph chunk: {exc}") from exc
            if chunk.owner != ctx.robot or key is None or not chunk.verify(key):
                raise StoreCorrupted(f"{store.path}: pose-graph chunk not signed by this robot")
            self._relay.hold_own(chunk)
            for offset, entry in enumerate(chunk.entries):
                own.entries[chunk.first_keyframe + offset] = entry
            own.signed_upto = max(own.signed_upto, chunk.first_keyframe + len(chunk.entries))
        for keyframe, entry in store.load_odometry().items():
            own.entries.setdefault(keyframe, entry)
        for keyframe in sorted(own.entries):
            odometry, covariance = own.entries[keyframe]
            try:
                self._pose_graph.add_keyframe(ctx.robot, keyframe, odometry, covariance)
            except ValueError as exc:
                raise StoreCorrupted(f"{store.path}: stored keyframe {keyframe}: {exc}") from exc
        if self._pose_graph.num_pending(ctx.robot) > 0:
            self.request_missed_keyframes()  # a gap left by an earlier crash

    # -- signing ---------------------------------------------------------------------------------

    def sign_chunks(self) -> None:
        """Sign the new keyframes of our own odometry as chunks, store and publish them."""
        ctx, own = self._ctx, self.own
        start = own.signed_upto
        while start in own.entries:
            entries: list[OdometryEntry] = []
            kf = start
            while kf in own.entries and len(entries) < MAX_CHUNK_KEYFRAMES:
                entries.append(own.entries[kf])
                kf += 1
            chunk = PoseGraphChunk(
                ctx.genesis.genesis_hash, ctx.robot, start, tuple(entries)
            ).signed(ctx.seed)
            self._relay.hold_own(chunk)
            if ctx.store is not None:
                ctx.store.put_chunk(ctx.robot, start, chunk.encode())
            ctx.publish("posegraph", chunk.encode())
            start = kf
        own.signed_upto = start
