"""Batch pose-graph optimisation with GTSAM (Levenberg-Marquardt, or GNC-TLS).

The factor graph (Dellaert & Kaess, "Factor Graphs for Robot Perception", 2017, sec. 2) has one
``Pose2`` variable per keyframe of every robot in the anchor's component, a ``PriorFactorPose2``
fixing the anchor's keyframe 0 at the origin, a ``BetweenFactorPose2`` per odometry edge and per
loop closure, each with Gaussian noise from its covariance. With ``robust="gnc"`` the loop
closures are robustified by Graduated Non-Convexity with the truncated-least-squares loss (Yang,
Antonante, Tzoumas & Carlone, "Graduated Non-Convexity for Robust Spatial Perception", IEEE RA-L
2020), GTSAM's ``GncOptimizer`` over Gauss-Newton inner solves; the prior and odometry are known
inliers, and so are the loop closures listed in ``known_inliers`` (the ``secured`` mode passes
the contract's validated ones: ``GncParams.setKnownInliers`` keeps their weight at 1 throughout,
so only the others are weighed by the robust kernel).

Variable key of ``(robot, keyframe)``: ``robot << 32 | keyframe`` (``vertex_key``).
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Collection, Mapping, Sequence
from typing import Any, cast

import gtsam
import numpy as np

from contracts.se2 import IDENTITY, Matrix3, Pose2, se2_compose, se2_inverse
from node.mapping.covariance import (
    LOOP_CLOSURE_BOUNDS,
    ODOMETRY_BOUNDS,
    CovarianceBounds,
    CovarianceCheck,
    sanitise,
)
from node.mapping.estimate import MapEstimate, RobustMode
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph

DEFAULT_LOOP_CLOSURE_SIGMAS: tuple[float, float, float] = (0.05, 0.05, 0.01)
"""Loop-closure standard deviations (m, m, rad) when a loop closure carries no covariance."""

PRIOR_SIGMAS: tuple[float, float, float] = (1e-6, 1e-6, 1e-6)
"""The anchor prior (or each robot's initial-pose prior): effectively a fixed frame."""

WEAK_PRIOR_SIGMAS: tuple[float, float, float] = (10.0, 10.0, 3.0)
"""With GNC, each non-anchor robot's keyframe 0 at its initial guess: a vague prior that keeps a
robot whose every loop closure GNC weighs out determinate."""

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
    """GTSAM Gaussian noise models of sanitised covariances (``node.mapping.covariance``),
    cached by covariance (many edges share one); ``adjusted`` counts what sanitising changed."""

    def __init__(
        self,
        odometry_bounds: CovarianceBounds = ODOMETRY_BOUNDS,
        loop_closure_bounds: CovarianceBounds = LOOP_CLOSURE_BOUNDS,
    ) -> None:
        self._cache: dict[Matrix3, Any] = {}
        self._odometry_bounds = odometry_bounds
        self._loop_closure_bounds = loop_closure_bounds
        self.adjusted: Counter[str] = Counter()
        self.default_loop_closure = gtsam.noiseModel.Diagonal.Sigmas(
            np.asarray(DEFAULT_LOOP_CLOSURE_SIGMAS)
        )
        self.prior = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(PRIOR_SIGMAS))
        self.weak_prior = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(WEAK_PRIOR_SIGMAS))

    def gaussian(self, covariance: Matrix3) -> Any:
        """``noiseModel.Gaussian.Covariance`` of a 9-float row-major covariance (unchecked)."""
        model = self._cache.get(covariance)
        if model is None:
            model = gtsam.noiseModel.Gaussian.Covariance(
                np.asarray(covariance, dtype=float).reshape(3, 3)
            )
            self._cache[covariance] = model
        return model

    def odometry(self, covariance: Matrix3) -> Any:
        """The odometry edge's Gaussian, its covariance held to the odometry bounds.

        Floored or too-loose covariances are clamped into the bounds; one that is not
        positive definite at all becomes the *loosest* admissible one (the ceiling, isotropic),
        never a tight default. Each case is counted in ``adjusted`` (``odometry_<check>``).
        """
        fixed, check = sanitise(covariance, self._odometry_bounds)
        if check is not CovarianceCheck.OK:
            self.adjusted[f"odometry_{check}"] += 1
        if fixed is None:
            b = self._odometry_bounds
            variances = [(b.ceiling_ratio * sigma) ** 2 for sigma in b.sigmas]
            fixed = cast(Matrix3, tuple(float(v) for v in np.diag(variances).reshape(9)))
        return self.gaussian(fixed)

    def loop_closure(self, covariance: Matrix3 | None) -> tuple[Any, CovarianceCheck]:
        """``(model or None, check)`` of a loop closure: ``None`` when its covariance is invalid
        or too loose (the edge is then left out, never given a default); a missing covariance
        gets the sensor model's default sigmas; a floored one its floored covariance."""
        if covariance is None:
            return self.default_loop_closure, CovarianceCheck.OK
        fixed, check = sanitise(covariance, self._loop_closure_bounds)
        if check is not CovarianceCheck.OK:
            self.adjusted[f"loop_closure_{check}"] += 1
        if fixed is None or check is CovarianceCheck.TOO_LOOSE:
            return None, check
        return self.gaussian(fixed), check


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
    known_inliers: Collection[int] = (),
    odometry_bounds: CovarianceBounds = ODOMETRY_BOUNDS,
    loop_closure_bounds: CovarianceBounds = LOOP_CLOSURE_BOUNDS,
) -> MapEstimate:
    """Optimise the anchor's component of ``graph`` with ``loop_closures``.

    Without ``initial_poses``: the robots reachable from ``anchor_robot`` through the (usable)
    loop closures are included, the others are listed in ``excluded_robots``; the anchor's
    keyframe 0 is the origin. With ``initial_poses`` (robot -> keyframe-0 pose in a world frame,
    e.g. the dead-reckoning baseline with true initial poses): every robot that has one is
    included with a tight prior there, robots without one are excluded (``anchor_robot`` is
    then unused). Raises ``ValueError`` for an unknown anchor (without ``initial_poses``) or mode.

    ``known_inliers`` (indices into ``loop_closures``; only with ``robust="gnc"``) are kept at
    weight 1 by GNC and seed the spanning tree of the initial guess before any other loop
    closure, so that a robust solve starts from the trusted edges. When every used loop closure
    is a known inlier there is nothing to weigh and the solve is plain LM.

    Every covariance is held to ``odometry_bounds`` / ``loop_closure_bounds`` (the sensor
    model; ``node.mapping.covariance``): a loop closure whose covariance is invalid or too
    loose is left out (``rejected_loop_closures``), never given a default.

    The initial guess is dead reckoning composed with each robot's origin from a spanning tree of
    loop closures (``spanning_origins``). Cost: one sparse LM solve, ~0.15-0.2 s for 8 x 600
    keyframes and 200 loop closures; GNC solves Gauss-Newton once per outer step (~20-40 steps).
    """
    start = time.perf_counter()
    if initial_poses is None and anchor_robot not in graph:
        raise ValueError(f"anchor robot {anchor_robot} is not in the pose graph")
    if robust not in ("none", "gnc"):
        raise ValueError(f"robust must be 'none' or 'gnc', got {robust!r}")
    noise = NoiseModels(odometry_bounds, loop_closure_bounds)
    lc_models: dict[int, Any] = {}
    rejected: dict[int, str] = {}
    candidates = []
    for i, lc in usable_loop_closures(graph, loop_closures):
        model, check = noise.loop_closure(lc.covariance)
        if model is None:
            rejected[i] = f"covariance_{check}"
        else:
            lc_models[i] = model
            candidates.append((i, lc))
    if initial_poses is not None:
        origins = {
            r: (float(initial_poses[r][0]), float(initial_poses[r][1]), float(initial_poses[r][2]))
            for r in graph.robots()
            if r in initial_poses
        }
        frame_anchor: int | None = None
    else:
        trusted = set(known_inliers) if robust == "gnc" else set()
        tree = [lc for i, lc in candidates if i in trusted]
        tree += [lc for i, lc in candidates if i not in trusted]
        origins = spanning_origins(graph, tree, anchor_robot)
        frame_anchor = anchor_robot
    included = tuple(sorted(origins))
    excluded = tuple(r for r in graph.robots() if r not in origins)
    used = [(i, lc) for i, lc in candidates if lc.sender in origins and lc.receiver in origins]
    used_indices = {i for i, _ in used}

    weighed = robust == "gnc" and bool(used_indices - set(known_inliers))
    # weighed: GNC weighs some loop closure (else the solve is plain LM)
    factors = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    known_factors: list[int] = []
    for robot in included:
        origin = origins[robot]
        key0 = vertex_key(robot, 0)
        if initial_poses is not None or robot == anchor_robot:
            known_factors.append(int(factors.size()))
            factors.add(gtsam.PriorFactorPose2(key0, to_gtsam(origin), noise.prior))
        elif weighed:
            # GNC may weigh every loop closure of a robot out (e.g. all of an attacker's): the
            # robot would then float and the linear system be singular. A vague prior at its
            # initial guess (WEAK_PRIOR_SIGMAS, ~1e-4 of a loop closure's information) keeps it
            # determinate without moving anything that is constrained.
            known_factors.append(int(factors.size()))
            factors.add(gtsam.PriorFactorPose2(key0, to_gtsam(origin), noise.weak_prior))
        for kf, dr in graph.dead_reckoning(robot).items():
            values.insert(vertex_key(robot, kf), to_gtsam(se2_compose(origin, dr)))
        for edge in graph.odometry_edges(robot):
            known_factors.append(int(factors.size()))
            factors.add(
                gtsam.BetweenFactorPose2(
                    vertex_key(robot, edge.keyframe - 1),
                    vertex_key(robot, edge.keyframe),
                    to_gtsam(edge.odometry),
                    noise.odometry(edge.covariance),
                )
            )
    lc_factor_index: dict[int, int] = {}
    inlier_lcs = set(known_inliers) & used_indices if robust == "gnc" else set()
    for i, lc in used:
        if i in inlier_lcs:
            known_factors.append(int(factors.size()))
        else:
            lc_factor_index[i] = int(factors.size())
        factors.add(
            gtsam.BetweenFactorPose2(
                vertex_key(lc.sender, lc.sender_keyframe),
                vertex_key(lc.receiver, lc.receiver_keyframe),
                to_gtsam(lc.transform),
                lc_models[i],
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
        gnc_params.setKnownInliers(known_factors)
        optimizer = gtsam.GncGaussNewtonOptimizer(factors, values, gnc_params)
        result = optimizer.optimize()
        factor_weights = np.asarray(optimizer.getWeights(), dtype=float)
        weights = {i: float(factor_weights[f]) for i, f in lc_factor_index.items()}
        weights |= dict.fromkeys(inlier_lcs, 1.0)
        final_error = float(
            sum(factor_weights[f] * factors.at(f).error(result) for f in range(int(factors.size())))
        )
        iterations = None
        converged = True
    else:
        lm = gtsam.LevenbergMarquardtOptimizer(factors, values, lm_params)
        result = lm.optimize()
        iterations = int(lm.iterations())
        final_error = float(factors.error(result))
        stalled = iterations == 0 and initial_error > lm_params.getAbsoluteErrorTol()
        converged = iterations < max_iterations and not stalled
        if robust == "gnc":
            iterations = None
            weights = dict.fromkeys(inlier_lcs, 1.0)

    poses: dict[int, dict[int, Pose2]] = {}
    for robot in included:
        n = graph.num_keyframes(robot)
        poses[robot] = {kf: from_gtsam(result.atPose2(vertex_key(robot, kf))) for kf in range(n)}
    converged = (
        converged
        and math.isfinite(final_error)
        and final_error <= initial_error * (1 + 1e-9) + 1e-9
        and all(math.isfinite(v) for kfs in poses.values() for p in kfs.values() for v in p)
    )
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
        converged=converged,
        rejected_loop_closures=dict(sorted(rejected.items())),
        covariance_adjustments=dict(sorted(noise.adjusted.items())),
    )
