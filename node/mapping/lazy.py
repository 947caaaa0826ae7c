"""``optimise`` that loads GTSAM on its first call (``node.runtime.ports.Optimiser``).

A node process imports GTSAM only once it first optimises its map: its start-up is shorter and
a node that never optimises (``--pgo-interval`` beyond the run) never maps it at all.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

from node.mapping.estimate import MapEstimate, RobustMode
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph


def optimise(
    graph: PoseGraph,
    loop_closures: Sequence[LoopClosureEdge],
    *,
    anchor_robot: int,
    robust: RobustMode,
    known_inliers: Collection[int] = (),
) -> MapEstimate:
    """``node.mapping.pgo.optimise``, imported now."""
    from node.mapping import pgo

    return pgo.optimise(graph, loop_closures, anchor_robot, robust, known_inliers=known_inliers)
