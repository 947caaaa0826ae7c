"""Pose-graph chunks: the signed chunks a node holds, and relaying them to peers that lack them.

A ``PoseGraphChunk`` is a run of one robot's odometry (at most ``MAX_CHUNK_KEYFRAMES``), signed
by that robot. Inputs: peers' chunks (``handle_chunk``: verified against the genesis key, then
added to the pose graph), our own freshly signed or restored chunks (``hold_own``), and each
peer's ``HeadAnnouncement.pose_graph`` summary (``relay_to``). Outputs: publications on
``robot/<us>/posegraph`` of the chunks a neighbour lacks, at most once per owner per
``NodeConfig.relay_cooldown_s`` except for older chunks a further-behind neighbour lacks (a
restarted node, say); counters ``posegraph_chunks`` and ``posegraph_relayed``.

Bounds on what a peer's valid key may make us hold: no chunk more than ``MAX_KEYFRAME_GAP``
beyond the robot's chain, no overlapping chunks, at most ``MAX_KEYFRAMES_PER_ROBOT`` keyframes
per robot (refusals are counted drops ``posegraph:too_far|overlap|robot_full``).
"""

from __future__ import annotations

import bisect

from node.mapping.pose_graph import PoseGraph
from node.runtime.context import NodeContext
from node.wire import PoseGraphChunk

MAX_KEYFRAME_GAP = 4096
"""Keyframes a peer's chunk may skip beyond the end of that robot's chain we hold (about four
hours of a robot's keyframes missed); a chunk further ahead is refused (``too_far``)."""
MAX_KEYFRAMES_PER_ROBOT = 8192
"""Keyframes of one peer robot held at most, in its chunks (``robot_full``): about 14 times a
2400 s run's, and about 26 MB of an honest node's RSS at worst (measured, ``bench_floods``)."""


def pose_graph_summary(graph: PoseGraph) -> tuple[tuple[int, int], ...]:
    """``(robot, keyframes held)`` of every robot in ``graph``, by robot id."""
    return tuple((robot, graph.num_keyframes(robot)) for robot in sorted(graph.robots()))


class PoseGraphRelay:
    """The chunks of one node's pose graph, by owner and first keyframe."""

    def __init__(self, ctx: NodeContext, pose_graph: PoseGraph) -> None:
        self._ctx = ctx
        self._pose_graph = pose_graph
        self.chunks: dict[int, dict[int, PoseGraphChunk]] = {}
        self._firsts: dict[int, list[int]] = {}  # owner -> first keyframes of peers' chunks
        self._keyframes_held: dict[int, int] = {}  # owner -> keyframes in those chunks
        self._relayed: dict[int, tuple[float, int]] = {}  # owner -> (time, from)

    def hold_own(self, chunk: PoseGraphChunk) -> None:
        """Keep one of our own signed chunks for relaying (its keyframes are already ours)."""
        self.chunks.setdefault(self._ctx.robot, {})[chunk.first_keyframe] = chunk

    def handle_chunk(self, payload: bytes) -> None:
        """A peer's chunk (``DecodeError`` on bad bytes; other refusals are counted drops)."""
        ctx = self._ctx
        chunk = PoseGraphChunk.decode(payload)
        if chunk.chain_id != ctx.genesis.genesis_hash:
            ctx.drop("posegraph:wrong_chain")
            return
        if chunk.owner == ctx.robot:
            return
        key = ctx.genesis.public_key(chunk.owner)
        if key is None:
            ctx.drop("posegraph:unknown_owner")
            return
        held = self.chunks.setdefault(chunk.owner, {})
        if chunk.first_keyframe in held:
            return
        refusal = self._refusal(chunk, held)
        if refusal is not None:
            ctx.drop(f"posegraph:{refusal}")
            return
        if not chunk.verify(key):
            ctx.drop("posegraph:bad_signature")
            return
        held[chunk.first_keyframe] = chunk
        bisect.insort(self._firsts.setdefault(chunk.owner, []), chunk.first_keyframe)
        self._keyframes_held[chunk.owner] = self._keyframes_held.get(chunk.owner, 0) + len(
            chunk.entries
        )
        graph = self._pose_graph
        graph.add_robot(chunk.owner)
        for offset, (odometry, covariance) in enumerate(chunk.entries):
            try:
                graph.add_keyframe(chunk.owner, chunk.first_keyframe + offset, odometry, covariance)
            except ValueError as exc:
                ctx.drop("posegraph:bad_keyframe", str(exc))
                return
        ctx.counters["posegraph_chunks"] += 1

    def _refusal(self, chunk: PoseGraphChunk, held: dict[int, PoseGraphChunk]) -> str | None:
        """Why a peer's chunk may not be held, before its signature is checked: it skips more
        than ``MAX_KEYFRAME_GAP`` keyframes (``too_far``), overlaps a chunk we hold of that
        robot (``overlap``: an honest robot signs disjoint runs) or would exceed
        ``MAX_KEYFRAMES_PER_ROBOT`` (``robot_full``)."""
        owner, first, end = (
            chunk.owner,
            chunk.first_keyframe,
            chunk.first_keyframe + len(chunk.entries),
        )
        chain_end = max(1, self._pose_graph.num_keyframes(owner))
        if first - chain_end > MAX_KEYFRAME_GAP:
            return "too_far"
        firsts = self._firsts.get(owner, [])
        i = bisect.bisect_left(firsts, first)
        if i > 0:
            before = held[firsts[i - 1]]
            if before.first_keyframe + len(before.entries) > first:
                return "overlap"
        if i < len(firsts) and firsts[i] < end:
            return "overlap"
        if self._keyframes_held.get(owner, 0) + len(chunk.entries) > MAX_KEYFRAMES_PER_ROBOT:
            return "robot_full"
        return None

    def relay_to(self, peer: int, peer_counts: dict[int, int]) -> None:
        """Publish the chunks a neighbour lacks, at most once per owner per cooldown."""
        ctx = self._ctx
        for owner, chunks in sorted(self.chunks.items()):
            if owner == peer:
                continue
            have = self._pose_graph.num_keyframes(owner)
            theirs = peer_counts.get(owner, 1)
            if theirs >= have:
                continue
            # A publication reaches every neighbour at once, so the cooldown is per owner: it
            # spares what the last relay sent (chunks ending beyond its ``theirs``) but not
            # older chunks a further-behind neighbour lacks (a restarted node, say).
            last = self._relayed.get(owner)
            sent_above: int | None = None
            if last is not None and ctx.now - last[0] < ctx.config.relay_cooldown_s:
                if theirs >= last[1]:
                    continue
                sent_above = last[1]
                self._relayed[owner] = (last[0], theirs)
            else:
                self._relayed[owner] = (ctx.now, theirs)
            for first in sorted(chunks):
                chunk = chunks[first]
                end = first + len(chunk.entries)
                if end > theirs and (sent_above is None or end <= sent_above):
                    ctx.publish("posegraph", chunk.encode())
                    ctx.counters["posegraph_relayed"] += 1
