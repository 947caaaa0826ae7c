"""Pose-graph chunks: the peers' signed chunks we hold, and relaying them to lagging peers.

(Being filled in: for now, the summary head announcements and statuses carry.)
"""

from __future__ import annotations

from node.mapping.pose_graph import PoseGraph


def pose_graph_summary(graph: PoseGraph) -> tuple[tuple[int, int], ...]:
    """``(robot, keyframes held)`` of every robot in ``graph``, by robot id."""
    return tuple((robot, graph.num_keyframes(robot)) for robot in sorted(graph.robots()))
