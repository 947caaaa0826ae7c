"""Pose-graph chunks: the signed chunks a node holds, and relaying them to peers that lack them.

A ``PoseGraphChunk`` is a run of one robot's odometry (at most ``MAX_CHUNK_KEYFRAMES``), signed
by that robot. Inputs: peers' chunks (``handle_chunk``: verified against the genesis key, then
added to the pose graph), our own freshly signed or restored chunks (``hold_own``), and each
peer's ``HeadAnnouncement.pose_graph`` summary (``relay_to``). Outputs: publications on
``robot/<us>/posegraph`` of the chunks a neighbour lacks, at most once per owner per
``NodeConfig.relay_cooldown_s`` except for older chunks a further-behind neighbour lacks (a
restarted node, say); counters ``posegraph_chunks`` and ``posegraph_relayed``.
"""

from __future__ import annotations

from node.mapping.pose_graph import PoseGraph
from node.runtime.context import NodeContext
from node.wire import PoseGraphChunk


def pose_graph_summary(graph: PoseGraph) -> tuple[tuple[int, int], ...]:
    """``(robot, keyframes held)`` of every robot in ``graph``, by robot id."""
    return tuple((robot, graph.num_keyframes(robot)) for robot in sorted(graph.robots()))


class PoseGraphRelay:
    """The chunks of one node's pose graph, by owner and first keyframe."""

    def __init__(self, ctx: NodeContext, pose_graph: PoseGraph) -> None:
        self._ctx = ctx
        self._pose_graph = pose_graph
        self.chunks: dict[int, dict[int, PoseGraphChunk]] = {}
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
        if not chunk.verify(key):
            ctx.drop("posegraph:bad_signature")
            return
        held[chunk.first_keyframe] = chunk
        graph = self._pose_graph
        graph.add_robot(chunk.owner)
        for offset, (odometry, covariance) in enumerate(chunk.entries):
            try:
                graph.add_keyframe(chunk.owner, chunk.first_keyframe + offset, odometry, covariance)
            except ValueError as exc:
                ctx.drop("posegraph:bad_keyframe", str(exc))
                return
        ctx.counters["posegraph_chunks"] += 1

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
