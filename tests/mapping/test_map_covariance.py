"""Covariance sanity in the back end: bounds relative to the sensor model, nothing silent."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bftslam.bench_pgo import SyntheticSwarm, make_synthetic_swarm
from contracts.se2 import Matrix3
from node.mapping.covariance import (
    LOOP_CLOSURE_BOUNDS,
    ODOMETRY_BOUNDS,
    CovarianceBounds,
    CovarianceCheck,
    sanitise,
)
from node.mapping.incremental import IncrementalMapper
from node.mapping.pgo import optimise
from node.mapping.pose_graph import PoseGraph
from runfiles.ape import ape

LC = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 1e-4)
INDEFINITE: Matrix3 = (1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, -1.0)  # det > 0, not PD
DIAGONAL_100: Matrix3 = (100.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 100.0)


@pytest.fixture(scope="module")
def swarm() -> SyntheticSwarm:
    return make_synthetic_swarm(robots=3, keyframes=150, loop_closures=15, seed=3)


def eigen(c: Matrix3) -> np.ndarray:
    return np.linalg.eigvalsh(np.asarray(c).reshape(3, 3))


def test_a_sensor_model_covariance_passes_unchanged() -> None:
    assert sanitise(LC, LOOP_CLOSURE_BOUNDS) == (LC, CovarianceCheck.OK)


@pytest.mark.parametrize(
    "bad",
    [
        INDEFINITE,
        (1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),  # asymmetric
        (float("nan"),) + (0.0,) * 8,
        (0.0,) * 9,
        (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0),  # 8 floats
    ],
)
def test_a_covariance_that_is_no_gaussian_is_invalid(bad: Matrix3) -> None:
    assert sanitise(bad, LOOP_CLOSURE_BOUNDS) == (None, CovarianceCheck.INVALID)


def test_a_too_tight_covariance_is_floored_and_the_condition_number_bounded() -> None:
    tiny = tuple(v * 1e-100 for v in LC)
    fixed, check = sanitise(tiny, LOOP_CLOSURE_BOUNDS)  # type: ignore[arg-type]
    assert check is CovarianceCheck.FLOORED and fixed is not None
    # never tighter than 1e-3 of the sensor model's sigma in any direction
    assert eigen(fixed).min() >= (1e-3 * 0.01) ** 2 * (1 - 1e-9)
    skewed: Matrix3 = (0.0025, 0.0, 0.0, 0.0, 1e-14, 0.0, 0.0, 0.0, 1e-4)
    fixed, check = sanitise(skewed, LOOP_CLOSURE_BOUNDS)
    assert check is CovarianceCheck.FLOORED and fixed is not None
    s = np.asarray(LOOP_CLOSURE_BOUNDS.sigmas)
    normalised = np.asarray(fixed).reshape(3, 3) / np.outer(s, s)
    assert np.linalg.cond(normalised) <= LOOP_CLOSURE_BOUNDS.max_condition * (1 + 1e-6)


def test_a_too_loose_covariance_is_flagged() -> None:
    fixed, check = sanitise(DIAGONAL_100, LOOP_CLOSURE_BOUNDS)
    assert check is CovarianceCheck.TOO_LOOSE
    assert fixed is not None and eigen(fixed).max() <= (100 * 0.05) ** 2 * (1 + 1e-9)


def test_bounds_are_checked() -> None:
    with pytest.raises(ValueError):
        CovarianceBounds((0.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        CovarianceBounds((1.0, 1.0, 1.0), floor_ratio=2.0)


def test_bad_loop_closure_covariances_are_left_out_never_given_a_tight_default(
    swarm: SyntheticSwarm,
) -> None:
    # An indefinite covariance used to be swapped for the tight default (0.05 m), so a false edge
    # entered the map with full weight; diagonal 100 passed as it was.
    edges = list(swarm.loop_closures)
    edges[2] = dataclasses.replace(edges[2], transform=(9.0, 9.0, 0.0), covariance=INDEFINITE)
    edges[3] = dataclasses.replace(edges[3], covariance=DIAGONAL_100)
    estimate = optimise(swarm.graph, edges, 0)
    assert estimate.rejected_loop_closures == {
        2: "covariance_invalid",
        3: "covariance_too_loose",
    }
    assert {2, 3} <= set(estimate.skipped_loop_closures)
    assert not {2, 3} & set(estimate.used_loop_closures)
    clean = optimise(swarm.graph, [e for i, e in enumerate(edges) if i not in (2, 3)], 0)
    assert ape(estimate.poses, swarm.ground_truth).rmse == pytest.approx(
        ape(clean.poses, swarm.ground_truth).rmse, rel=1e-6
    )
    mapper = IncrementalMapper(anchor_robot=0)
    for robot in swarm.graph.robots():
        for odo in swarm.graph.odometry_edges(robot):
            mapper.add_keyframe(robot, odo.keyframe, odo.odometry, odo.covariance)
    for edge in edges:
        mapper.add_loop_closure(edge)
    incremental = mapper.estimate()
    assert incremental.rejected_loop_closures == estimate.rejected_loop_closures


def test_odometry_claiming_1e_100_no_longer_stalls_levenberg_marquardt(
    swarm: SyntheticSwarm,
) -> None:
    # With odometry covariances scaled by 1e-100, LM stopped after 0 iterations, silently, and
    # returned the dead-reckoning guess. Floored, it solves as with honest covariances.
    graph = PoseGraph()
    for robot in swarm.graph.robots():
        for edge in swarm.graph.odometry_edges(robot):
            tiny = tuple(v * 1e-100 for v in edge.covariance)
            graph.add_keyframe(robot, edge.keyframe, edge.odometry, tiny)  # type: ignore[arg-type]
    estimate = optimise(graph, swarm.loop_closures, 0)
    assert estimate.covariance_adjustments == {"odometry_floored": 3 * 149}
    assert estimate.converged and estimate.iterations is not None and estimate.iterations >= 1
    assert estimate.final_error < 0.5 * estimate.initial_error  # old main: 0 iterations, equal
    baseline = optimise(swarm.graph, [], 0, initial_poses=swarm.initial_poses)
    # stiff (floored) odometry still beats dead reckoning; old main returned its initial guess
    assert (
        ape(estimate.poses, swarm.ground_truth).rmse
        < 0.7 * ape(baseline.poses, swarm.ground_truth).rmse
    )


def test_honest_covariances_are_not_adjusted(swarm: SyntheticSwarm) -> None:
    estimate = optimise(swarm.graph, swarm.loop_closures, 0)
    assert estimate.covariance_adjustments == {} and estimate.rejected_loop_closures == {}
    assert estimate.converged


def test_a_solve_that_runs_out_of_iterations_is_reported(swarm: SyntheticSwarm) -> None:
    assert not optimise(swarm.graph, swarm.loop_closures, 0, max_iterations=1).converged
    assert ODOMETRY_BOUNDS.sigmas == (0.01, 0.01, 0.01)
