"""Batch pose-graph optimisation with GTSAM (Levenberg-Marquardt, or GNC-TLS).

The factor graph (Dellaert & Kaess, "Factor Graphs for Robot Perception", 2017, sec. 2) has one
``Pose2`` variable per keyframe of every robot in the anchor's component, a ``PriorFactorPose2``
fixing the anchor's keyframe 0 at the origin, a ``BetweenFactorPose2`` per odometry edge and per
loop closure, each with Gaussian noise from its covariance. With ``robust="gnc"`` the loop
closures are robustified by Graduated Non-Convexity with the truncated-least-squares loss (Yang,
Antonante, Tzoumas & Carlone, "Graduated Non-Convexity for Robust Spatial Perception", IEEE RA-L
2020), GTSAM's ``GncOptimizer`` over Gauss-Newton inner solves; the prior and odometry are known
inliers.

Variable key of ``(robot, keyframe)``: ``robot << 32 | keyframe`` (``vertex_key``).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import gtsam
import numpy as np

from contracts.se2 import IDENTITY, Matrix3, Pose2, se2_compose, se2_inverse
from node.mapping.estimate import MapEstimate, RobustMode
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph, is_covariance

DEFAULT_LOOP_CLOSURE_SIGMAS: tuple[float, float, float] = (0.05, 0.05, 0.01)
"""Loop-closure standard deviations (m, m, rad) when a loop closure carries no covariance."""

PRIOR_SIGMAS: tuple[float, float, float] = (1e-6, 1e-6, 1e-6)
"""The anchor prior (or each robot's initial-pose prior): effectively a fixed frame."""

GNC_STEP = 2.0
"""Factor by which GNC moves its control parameter towards the non-convex loss per outer step."""

_KEY_SHIFT = 32
_KEYFRAME_MASK = (1 << _KEY_SHIFT) - 1


def vertex_key(robot: int, keyframe: int) -> int:
    """GTSAM key of vertex ``(robot, keyframe)``: ``robot << 32 | keyframe``."""
    if not 0 <= keyframe <= _KEYFRAME_MASK or not 0 <= robot <= 0xFFFF:
        raise ValueError(f"vertex out of range: robot {robot}, keyframe {keyframe}")
    return (robot << _KEY_SHIFT) | keyframe


def key_vertex(key: int) -> tuple[int, int]:
    """Inverse of ``vertex_key``."""
    return (key >> _KEY_SHIFT, key & _KEYFRAME_MASK)


class NoiseModels:
    """Caches GTSAM Gaussian noise models by covariance (many edges share one)."""

    def __init__(self) -> None:
        self._cache: dict[Matrix3, Any] = {}
        self.default_loop_closure = gtsam.noiseModel.Diagonal.Sigmas(
            np.asarray(DEFAULT_LOOP_CLOSURE_SIGMAS)
        )
        self.prior = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(PRIOR_SIGMAS))

    def gaussian(self, covariance: Matrix3) -> Any:
        """``noiseModel.Gaussian.Covariance`` of a 9-float row-major covariance."""
        model = self._cache.get(covariance)
        if model is None:
            model = gtsam.noiseModel.Gaussian.Covariance(
                np.asarray(covariance, dtype=float).reshape(3, 3)
            )
            self._cache[covariance] = model
        return model

    def loop_closure(self, covariance: Matrix3 | None) -> Any:
        """The loop closure's Gaussian, or the default one when missing or not SPD."""
        if covariance is None or not is_covariance(covariance):
            return self.default_loop_closure
        return self.gaussian(covariance)


def to_gtsam(pose: Pose2) -> Any:
    """``gtsam.Pose2`` of an ``(x, y, theta)`` tuple."""
    return gtsam.Pose2(pose[0], pose[1], pose[2])


def from_gtsam(pose: Any) -> Pose2:
    """``(x, y, theta)`` of a ``gtsam.Pose2``."""
    return (float(pose.x()), float(pose.y()), float(pose.theta()))


def usable_loop_closures(
    graph: PoseGraph, loop_closures: Sequence[LoopClosureEdge]
) -> list[tuple[int, LoopClosureEdge]]:
    """``(index, edge)`` of the loop closures whose both endpoints are in ``graph``."""
    return [
        (i, lc)
        for i, lc in enumerate(loop_closures)
        if graph.has_vertex(lc.sender, lc.sender_keyframe)
        and graph.has_vertex(lc.receiver, lc.receiver_keyframe)
    ]


def spanning_origins(
    graph: PoseGraph, edges: Sequence[LoopClosureEdge], anchor_robot: int
) -> dict[int, Pose2]:
    """Origins (keyframe-0 poses, anchor frame) of the robots reachable from ``anchor_robot``.

    Breadth-first over robots; each new robot ``r`` is placed through the first loop closure
    reaching it from a placed neighbour ``n``: ``P_r = P_n * T`` (``n`` the sender) or
    ``P_r = P_n * T^-1`` (``n`` the receiver), then ``O_r = P_r * DR_r(k_r)^-1``.
    """
    adjacency: dict[int, list[LoopClosureEdge]] = {}
    for lc in edges:
        if lc.sender != lc.receiver:
            adjacency.setdefault(lc.sender, []).append(lc)
            adjacency.setdefault(lc.receiver, []).append(lc)
    origins = {anchor_robot: IDENTITY}
    queue = deque([anchor_robot])
    while queue:
        robot = queue.popleft()
        origin = origins[robot]
        for lc in adjacency.get(robot, []):
            if lc.sender == robot:
                other, own_kf, other_kf, rel = (
                    lc.receiver,
                    lc.sender_keyframe,
                    lc.receiver_keyframe,
                    lc.transform,
                )
            else:
                other, own_kf, other_kf, rel = (
                    lc.sender,
                    lc.receiver_keyframe,
                    lc.sender_keyframe,
                    se2_inverse(lc.transform),
                )
            if other in origins:
                continue
            own_pose = se2_compose(origin, graph.dead_reckoning_pose(robot, own_kf))
            other_pose = se2_compose(own_pose, rel)
            origins[other] = se2_compose(
                other_pose, se2_inverse(graph.dead_reckoning_pose(other, other_kf))
            )
            queue.append(other)
    return origins


def optimise(
    graph: PoseGraph,
    loop_closures: Sequence[LoopClosureEdge],
    anchor_robot: int,
    robust: RobustMode = "none",
    initial_poses: Mapping[int, Pose2] | None = None,
    *,
    max_iterations: int = 100,
) -> MapEstimate:
    """Optimise the anchor's component of ``graph`` with ``loop_closures``.

    Without ``initial_poses``: the robots reachable from ``anchor_robot`` through the (usable)
    loop closures are included, the others are listed in ``excluded_robots``; the anchor's
    keyframe 0 is the origin. With ``initial_poses`` (robot -> keyframe-0 pose in a world frame,
    e.g. the dead-reckoning baseline with true initial poses): every robot that has one is
    included with a tight prior there, robots without one are excluded (``anchor_robot`` is
    then unused). Raises ``ValueError`` for an unknown anchor (without ``initial_poses``) or mode.

    The initial guess is dead reckoning composed with each robot's origin from a spanning tree of
    loop closures (``spanning_origins``). Cost: one sparse LM solve, ~0.15-0.2 s for 8 x 600
    keyframes and 200 loop closures; GNC solves Gauss-Newton once per outer step (~20-40 steps).
    """
    start = time.perf_counter()
    if initial_poses is None and anchor_robot not in graph:
        raise ValueError(f"anchor robot {anchor_robot} is not in the pose graph")
    if robust not in ("none", "gnc"):
        raise ValueError(f"robust must be 'none' or 'gnc', got {robust!r}")
    candidates = usable_loop_closures(graph, loop_closures)
    if initial_poses is not None:
        origins = {
            r: (float(initial_poses[r][0]), float(initial_poses[r][1]), float(initial_poses[r][2]))
            for r in graph.robots()
            if r in initial_poses
        }
        frame_anchor: int | None = None
    else:
        origins = spanning_origins(graph, [lc for _, lc in candidates], anchor_robot)
        frame_anchor = anchor_robot
    included = tuple(sorted(origins))
    excluded = tuple(r for r in graph.robots() if r not in origins)
    used = [(i, lc) for i, lc in candidates if lc.sender in origins and lc.receiver in origins]
    used_indices = {i for i, _ in used}

    noise = NoiseModels()
    factors = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    known_inliers: list[int] = []
    for robot in included:
        origin = origins[robot]
        key0 = vertex_key(robot, 0)
        if initial_poses is not None or robot == anchor_robot:
            known_inliers.append(int(factors.size()))
            factors.add(gtsam.PriorFactorPose2(key0, to_gtsam(origin), noise.prior))
        for kf, dr in graph.dead_reckoning(robot).items():
            values.insert(vertex_key(robot, kf), to_gtsam(se2_compose(origin, dr)))
        for edge in graph.odometry_edges(robot):
            known_inliers.append(int(factors.size()))
            factors.add(
                gtsam.BetweenFactorPose2(
                    vertex_key(robot, edge.keyframe - 1),
                    vertex_key(robot, edge.keyframe),
                    to_gtsam(edge.odometry),
                    noise.gaussian(edge.covariance),
                )
            )
    lc_factor_index: dict[int, int] = {}
    for i, lc in used:
        lc_factor_index[i] = int(factors.size())
        factors.add(
            gtsam.BetweenFactorPose2(
                vertex_key(lc.sender, lc.sender_keyframe),
                vertex_key(lc.receiver, lc.receiver_keyframe),
                to_gtsam(lc.transform),
                noise.loop_closure(lc.covariance),
            )
        )

    initial_error = float(factors.error(values))
    # One COLAMD ordering for the whole solve: GNC re-creates its inner optimiser per outer step.
    ordering = factors.orderingCOLAMD()
    lm_params = gtsam.LevenbergMarquardtParams()
    lm_params.setMaxIterations(max_iterations)
    lm_params.setOrdering(ordering)
    weights: dict[int, float] = {}
    iterations: int | None
    if robust == "gnc" and lc_factor_index:
        # Inner solver: Gauss-Newton. Each GNC step starts from the previous step's solution of
        # a slightly less convex problem, so undamped steps converge; on a 2400 s thesis map
        # (4,500 poses, 950 loop closures, 217 outliers) it finds the same inliers and RMSE as
        # LM inner solves in a third of the time (docs/results.md).
        gn_params = gtsam.GaussNewtonParams()
        gn_params.setMaxIterations(max_iterations)
        gn_params.setOrdering(ordering)
        gnc_params = gtsam.GncGaussNewtonParams(gn_params)
        gnc_params.setLossType(gtsam.GncLossType.TLS)
        # Control-parameter step of the graduation (GTSAM's default 1.4). On three 2400 s thesis
        # maps with 3-5 Byzantine robots (280-480 outliers of ~1,000 loop closures) 2.0 selects
        # the same inlier set in half the time; over the whole thesis suite GNC's mean RMSE
        # moved by at most 0.01 m (5 Byzantines) and not at all with fewer.
        gnc_params.setLambdaStep(GNC_STEP)
        gnc_params.setKnownInliers(known_inliers)
        optimizer = gtsam.GncGaussNewtonOptimizer(factors, values, gnc_params)
        result = optimizer.optimize()
        factor_weights = np.asarray(optimizer.getWeights(), dtype=float)
        weights = {i: float(factor_weights[f]) for i, f in lc_factor_index.items()}
        final_error = float(
            sum(factor_weights[f] * factors.at(f).error(result) for f in range(int(factors.size())))
        )
        iterations = None
    else:
        lm = gtsam.LevenbergMarquardtOptimizer(factors, values, lm_params)
        result = lm.optimize()
        iterations = int(lm.iterations())
        final_error = float(factors.error(result))
        if robust == "gnc":
            iterations = None

    poses: dict[int, dict[int, Pose2]] = {}
    for robot in included:
        n = graph.num_keyframes(robot)
        poses[robot] = {kf: from_gtsam(result.atPose2(vertex_key(robot, kf))) for kf in range(n)}
    return MapEstimate(
        poses=poses,
        included_robots=included,
        excluded_robots=excluded,
        anchor_robot=frame_anchor,
        robust=robust,
        used_loop_closures=tuple(sorted(used_indices)),
        skipped_loop_closures=tuple(i for i in range(len(loop_closures)) if i not in used_indices),
        inlier_weights=weights,
        iterations=iterations,
        initial_error=initial_error,
        final_error=final_error,
        wall_time_s=time.perf_counter() - start,
    )
