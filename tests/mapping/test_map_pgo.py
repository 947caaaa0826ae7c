"""Batch PGO: accuracy vs dead reckoning, GNC outlier rejection, components, frames."""

from __future__ import annotations

import dataclasses
import math

import pytest

from bftslam.bench_pgo import SyntheticSwarm, make_synthetic_swarm
from contracts.se2 import se2_compose
from node.mapping.pgo import key_vertex, optimise, vertex_key
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from runfiles.ape import ape


@pytest.fixture(scope="module")
def swarm() -> SyntheticSwarm:
    return make_synthetic_swarm(robots=3, keyframes=150, loop_closures=15, seed=3)


def corrupt(edge: LoopClosureEdge, offset: float = 9.0) -> LoopClosureEdge:
    """The thesis's constant Byzantine attack: +9 m on dx and dy."""
    x, y, theta = edge.transform
    return dataclasses.replace(edge, transform=(x + offset, y + offset, theta))


def test_vertex_key_round_trips() -> None:
    assert key_vertex(vertex_key(65535, 2**32 - 1)) == (65535, 2**32 - 1)
    with pytest.raises(ValueError):
        vertex_key(0, -1)


def test_dead_reckoning_baseline_with_initial_poses_is_dead_reckoning(
    swarm: SyntheticSwarm,
) -> None:
    estimate = optimise(swarm.graph, [], anchor_robot=0, initial_poses=swarm.initial_poses)
    assert estimate.included_robots == (0, 1, 2)
    assert estimate.excluded_robots == ()
    assert estimate.anchor_robot is None
    for robot in range(3):
        dr = swarm.graph.dead_reckoning(robot)
        for kf in (0, 75, 149):
            expected = se2_compose(swarm.initial_poses[robot], dr[kf])
            assert estimate.poses[robot][kf] == pytest.approx(expected, abs=1e-5)


def test_pgo_with_exact_loop_closures_beats_dead_reckoning(swarm: SyntheticSwarm) -> None:
    baseline = optimise(swarm.graph, [], anchor_robot=0, initial_poses=swarm.initial_poses)
    estimate = optimise(swarm.graph, swarm.loop_closures, anchor_robot=0)
    assert estimate.included_robots == (0, 1, 2)
    assert estimate.used_loop_closures == tuple(range(len(swarm.loop_closures)))
    assert estimate.poses[0][0] == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    assert estimate.final_error < estimate.initial_error
    assert estimate.iterations is not None and estimate.iterations >= 1
    dr_ape = ape(baseline.poses, swarm.ground_truth).rmse
    pgo_ape = ape(estimate.poses, swarm.ground_truth).rmse
    assert pgo_ape < 0.5 * dr_ape


def test_wrong_loop_closure_wrecks_lm_but_gnc_rejects_it(swarm: SyntheticSwarm) -> None:
    bad_index = 5
    edges = list(swarm.loop_closures)
    edges[bad_index] = corrupt(edges[bad_index])
    clean = ape(optimise(swarm.graph, swarm.loop_closures, 0).poses, swarm.ground_truth).rmse
    lm = ape(optimise(swarm.graph, edges, 0).poses, swarm.ground_truth).rmse
    gnc_estimate = optimise(swarm.graph, edges, 0, robust="gnc")
    gnc = ape(gnc_estimate.poses, swarm.ground_truth).rmse
    assert lm > 3.0 * clean and lm > 0.5
    assert gnc_estimate.inlier_weights[bad_index] < 0.05
    assert gnc_estimate.outliers() == (bad_index,)
    assert all(w > 0.9 for i, w in gnc_estimate.inlier_weights.items() if i != bad_index)
    assert gnc < 1.5 * clean + 0.05
    assert gnc_estimate.iterations is None


def test_gnc_without_outliers_matches_lm(swarm: SyntheticSwarm) -> None:
    lm = optimise(swarm.graph, swarm.loop_closures, 0)
    gnc = optimise(swarm.graph, swarm.loop_closures, 0, robust="gnc")
    assert gnc.outliers() == ()
    for robot in lm.poses:
        for kf in (0, 70, 149):
            assert gnc.poses[robot][kf][:2] == pytest.approx(lm.poses[robot][kf][:2], abs=1e-3)


def test_disconnected_robots_are_excluded_and_reported(swarm: SyntheticSwarm) -> None:
    between_0_1 = [lc for lc in swarm.loop_closures if {lc.sender, lc.receiver} == {0, 1}]
    assert between_0_1
    dangling = LoopClosureEdge(2, 10_000, 0, 3, (0.0, 0.0, 0.0))
    edges = [*between_0_1, dangling]
    estimate = optimise(swarm.graph, edges, anchor_robot=1)
    assert estimate.included_robots == (0, 1)
    assert estimate.excluded_robots == (2,)
    assert set(estimate.poses) == {0, 1}
    assert estimate.poses[1][0] == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    assert estimate.skipped_loop_closures == (len(edges) - 1,)
    alone = optimise(swarm.graph, [], anchor_robot=2)
    assert alone.included_robots == (2,)
    assert alone.excluded_robots == (0, 1)
    for kf, pose in swarm.graph.dead_reckoning(2).items():
        assert alone.poses[2][kf] == pytest.approx(pose, abs=1e-5)


def test_initial_guess_spanning_tree_places_robots_through_either_direction() -> None:
    graph = PoseGraph()
    cov = (1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4)
    for robot in (0, 1, 2):
        for kf in range(1, 4):
            graph.add_keyframe(robot, kf, (1.0, 0.0, 0.0), cov)
    # Robot 1 is 5 m to the left of robot 0, facing the same way; robot 2 is rotated by pi.
    edges = [
        LoopClosureEdge(0, 2, 1, 2, (0.0, 5.0, 0.0)),
        LoopClosureEdge(2, 1, 1, 1, (0.0, 0.0, math.pi)),
    ]
    estimate = optimise(graph, edges, anchor_robot=0)
    assert estimate.poses[1][0] == pytest.approx((0.0, 5.0, 0.0), abs=1e-6)
    x, y, theta = estimate.poses[2][1]
    assert (x, y, abs(theta)) == pytest.approx((1.0, 5.0, math.pi), abs=1e-6)


def test_rejects_unknown_anchor_and_mode(swarm: SyntheticSwarm) -> None:
    with pytest.raises(ValueError):
        optimise(swarm.graph, [], anchor_robot=99)
    with pytest.raises(ValueError):
        optimise(swarm.graph, [], anchor_robot=0, robust="huber")  # type: ignore[arg-type]


def test_known_inliers_keep_full_weight_and_the_rest_are_weighed(swarm: SyntheticSwarm) -> None:
    # The secured mode's contract: a loop closure the contract validated is never voted out,
    # the others are weighed by GNC. Trusting a corrupted edge shows the trust is real.
    trusted_bad, other_bad = 5, 9
    edges = list(swarm.loop_closures)
    edges[trusted_bad] = corrupt(edges[trusted_bad])
    edges[other_bad] = corrupt(edges[other_bad])
    plain = optimise(swarm.graph, edges, 0, robust="gnc")
    assert set(plain.outliers()) == {trusted_bad, other_bad}
    trusting = optimise(swarm.graph, edges, 0, robust="gnc", known_inliers={trusted_bad, 0})
    assert trusting.inlier_weights[trusted_bad] == 1.0
    assert trusting.inlier_weights[0] == 1.0
    assert trusting.inlier_weights[other_bad] < 0.05
    trusting_rmse = ape(trusting.poses, swarm.ground_truth).rmse
    assert trusting_rmse > 2 * ape(plain.poses, swarm.ground_truth).rmse


def test_only_known_inliers_is_least_squares(swarm: SyntheticSwarm) -> None:
    every = set(range(len(swarm.loop_closures)))
    lm = optimise(swarm.graph, swarm.loop_closures, 0)
    trusted = optimise(swarm.graph, swarm.loop_closures, 0, robust="gnc", known_inliers=every)
    assert trusted.inlier_weights == dict.fromkeys(every, 1.0)
    for robot in lm.poses:
        for kf in (0, 70, 149):
            assert trusted.poses[robot][kf] == pytest.approx(lm.poses[robot][kf], abs=1e-9)


def test_known_inliers_are_ignored_by_least_squares(swarm: SyntheticSwarm) -> None:
    lm = optimise(swarm.graph, swarm.loop_closures, 0)
    again = optimise(swarm.graph, swarm.loop_closures, 0, known_inliers={1, 2})
    assert again.inlier_weights == {} and again.poses == lm.poses
