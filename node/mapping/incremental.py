"""Incremental pose-graph optimisation with iSAM2 (Kaess et al., "iSAM2: Incremental smoothing
and mapping using the Bayes tree", IJRR 2012).

Same factor graph as ``node.mapping.pgo`` (anchor prior, odometry and loop-closure
``BetweenFactorPose2``), grown as keyframes and loop closures arrive. A robot joins the
anchor's component when a loop closure reaches it from a robot already in; until then its
keyframes wait in the ``PoseGraph``. No robust kernel: use ``pgo.optimise(..., robust="gnc")``
for outlier rejection.
"""

from __future__ import annotations

import math
import time
from typing import Any

import gtsam

from contracts.se2 import Matrix3, Pose2, se2_compose, se2_inverse
from node.mapping.pgo import MapEstimate, NoiseModels, from_gtsam, to_gtsam, vertex_key
from node.mapping.pose_graph import DEFAULT_ODOMETRY_COVARIANCE, LoopClosureEdge, PoseGraph


class IncrementalMapper:
    """An iSAM2 map of the anchor's component, updated in place.

    ``add_keyframe`` / ``add_loop_closure`` buffer; ``update`` pushes everything usable into
    iSAM2 in one ``ISAM2.update``; ``estimate`` updates when needed and returns a ``MapEstimate``
    (``iterations`` = number of iSAM2 updates so far).
    """

    def __init__(
        self,
        anchor_robot: int,
        *,
        relinearize_threshold: float = 0.1,
        relinearize_skip: int = 1,
    ) -> None:
        self.anchor_robot = anchor_robot
        self.graph = PoseGraph()
        self.graph.add_robot(anchor_robot)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(relinearize_threshold)
        params.relinearizeSkip = relinearize_skip
        self._isam = gtsam.ISAM2(params)
        self._noise = NoiseModels()
        self._rejected: dict[int, str] = {}
        self._origins: dict[int, Pose2] = {}
        self._pushed: dict[int, int] = {}
        self._pending: list[tuple[int, LoopClosureEdge]] = []
        self._used: list[int] = []
        self._num_loop_closures = 0
        self._updates = 0
        self._dirty = True
        self._new_factors: Any = None
        self._new_values: Any = None
        self.update_times_s: list[float] = []

    def add_keyframe(
        self,
        robot: int,
        keyframe: int,
        odometry: Pose2,
        covariance: Matrix3 = DEFAULT_ODOMETRY_COVARIANCE,
    ) -> bool:
        """Buffer a keyframe (see ``PoseGraph.add_keyframe``); ``True`` when new."""
        added = self.graph.add_keyframe(robot, keyframe, odometry, covariance)
        self._dirty = self._dirty or added
        return added

    def add_loop_closure(self, edge: LoopClosureEdge) -> bool:
        """Buffer a loop closure (deduplicated); ``True`` when new."""
        if not self.graph.add_loop_closure(edge):
            return False
        self._pending.append((self._num_loop_closures, edge))
        self._num_loop_closures += 1
        self._dirty = True
        return True

    def _pose(self, robot: int, keyframe: int) -> Pose2:
        key = vertex_key(robot, keyframe)
        if self._new_values.exists(key):
            return from_gtsam(self._new_values.atPose2(key))
        return from_gtsam(self._isam.calculateEstimatePose2(key))

    def _push_keyframes(self, robot: int) -> None:
        """Add the robot's not-yet-pushed prefix keyframes, guessed by odometry from the last."""
        start = self._pushed.get(robot, 0)
        end = self.graph.num_keyframes(robot)
        if start == 0:
            origin = self._origins[robot]
            self._new_values.insert(vertex_key(robot, 0), to_gtsam(origin))
            if robot == self.anchor_robot:
                self._new_factors.add(
                    gtsam.PriorFactorPose2(
                        vertex_key(robot, 0), to_gtsam(origin), self._noise.prior
                    )
                )
            start = 1
        if start >= end:
            self._pushed[robot] = max(end, self._pushed.get(robot, 0))
            return
        previous = self._pose(robot, start - 1)
        edges = self.graph.odometry_edges(robot)
        for kf in range(start, end):
            edge = edges[kf - 1]
            previous = se2_compose(previous, edge.odometry)
            self._new_values.insert(vertex_key(robot, kf), to_gtsam(previous))
            self._new_factors.add(
                gtsam.BetweenFactorPose2(
                    vertex_key(robot, kf - 1),
                    vertex_key(robot, kf),
                    to_gtsam(edge.odometry),
                    self._noise.odometry(edge.covariance),
                )
            )
        self._pushed[robot] = end

    def _in_map(self, robot: int, keyframe: int) -> bool:
        return keyframe < self._pushed.get(robot, 0)

    def _join_robots(self) -> None:
        """Place robots reached by a pending loop closure from the component (BFS order)."""
        changed = True
        while changed:
            changed = False
            for _, lc in self._pending:
                sender_in = lc.sender in self._origins
                receiver_in = lc.receiver in self._origins
                if sender_in == receiver_in:
                    continue
                if sender_in and self._in_map(lc.sender, lc.sender_keyframe):
                    other, other_kf = lc.receiver, lc.receiver_keyframe
                    other_pose = se2_compose(
                        self._pose(lc.sender, lc.sender_keyframe), lc.transform
                    )
                elif receiver_in and self._in_map(lc.receiver, lc.receiver_keyframe):
                    other, other_kf = lc.sender, lc.sender_keyframe
                    other_pose = se2_compose(
                        self._pose(lc.receiver, lc.receiver_keyframe), se2_inverse(lc.transform)
                    )
                else:
                    continue
                if not self.graph.has_vertex(other, other_kf):
                    continue
                dr = self.graph.dead_reckoning_pose(other, other_kf)
                self._origins[other] = se2_compose(other_pose, se2_inverse(dr))
                self._push_keyframes(other)
                changed = True

    def update(self) -> float:
        """Push every usable keyframe and loop closure into iSAM2; returns the wall time (s)."""
        start = time.perf_counter()
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        if not self._origins:
            self._origins[self.anchor_robot] = (0.0, 0.0, 0.0)
        for robot in list(self._origins):
            self._push_keyframes(robot)
        self._join_robots()
        still_pending: list[tuple[int, LoopClosureEdge]] = []
        for index, lc in self._pending:
            if self._in_map(lc.sender, lc.sender_keyframe) and self._in_map(
                lc.receiver, lc.receiver_keyframe
            ):
                model, check = self._noise.loop_closure(lc.covariance)
                if model is None:  # left out for its covariance, never given a default
                    self._rejected[index] = f"covariance_{check}"
                    continue
                self._new_factors.add(
                    gtsam.BetweenFactorPose2(
                        vertex_key(lc.sender, lc.sender_keyframe),
                        vertex_key(lc.receiver, lc.receiver_keyframe),
                        to_gtsam(lc.transform),
                        model,
                    )
                )
                self._used.append(index)
            else:
                still_pending.append((index, lc))
        self._pending = still_pending
        if self._new_factors.size() > 0 or self._new_values.size() > 0:
            self._isam.update(self._new_factors, self._new_values)
            self._updates += 1
        self._new_factors = None
        self._new_values = None
        self._dirty = False
        elapsed = time.perf_counter() - start
        self.update_times_s.append(elapsed)
        return elapsed

    def estimate(self) -> MapEstimate:
        """The current map in the anchor frame (updates first when something is buffered).

        ``used_loop_closures`` / ``skipped_loop_closures`` index loop closures in arrival order.
        """
        start = time.perf_counter()
        if self._dirty:
            self.update()
        result = self._isam.calculateEstimate()
        poses = {
            robot: {
                kf: from_gtsam(result.atPose2(vertex_key(robot, kf)))
                for kf in range(self._pushed.get(robot, 0))
            }
            for robot in sorted(self._origins)
        }
        error = float(self._isam.getFactorsUnsafe().error(result))
        return MapEstimate(
            poses=poses,
            included_robots=tuple(sorted(self._origins)),
            excluded_robots=tuple(r for r in self.graph.robots() if r not in self._origins),
            anchor_robot=self.anchor_robot,
            robust="none",
            used_loop_closures=tuple(sorted(self._used)),
            skipped_loop_closures=tuple(sorted([*(i for i, _ in self._pending), *self._rejected])),
            iterations=self._updates,
            initial_error=error,
            final_error=error,
            wall_time_s=time.perf_counter() - start,
            converged=math.isfinite(error),
            rejected_loop_closures=dict(sorted(self._rejected.items())),
            covariance_adjustments=dict(sorted(self._noise.adjusted.items())),
        )
