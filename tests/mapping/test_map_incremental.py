"""iSAM2 mapper: agrees with batch LM, handles late joiners and out-of-order keyframes."""

from __future__ import annotations

import math

import pytest

from bftslam.bench_pgo import bench_pgo, make_synthetic_swarm
from node.mapping.incremental import IncrementalMapper
from node.mapping.pgo import optimise


def test_incremental_matches_batch_when_replayed_in_time_order() -> None:
    swarm = make_synthetic_swarm(robots=3, keyframes=80, loop_closures=10, seed=5)
    mapper = IncrementalMapper(anchor_robot=0)
    arrivals: dict[int, list[int]] = {}
    for i, lc in enumerate(swarm.loop_closures):
        arrivals.setdefault(max(lc.sender_keyframe, lc.receiver_keyframe), []).append(i)
    for kf in range(1, 80):
        for robot in range(3):
            edge = swarm.graph.odometry_edges(robot)[kf - 1]
            mapper.add_keyframe(robot, kf, edge.odometry, edge.covariance)
        for i in arrivals.get(kf, []) + (arrivals.get(0, []) if kf == 1 else []):
            mapper.add_loop_closure(swarm.loop_closures[i])
        mapper.update()
    for _ in range(3):
        mapper.update()
    incremental = mapper.estimate()
    batch = optimise(swarm.graph, swarm.loop_closures, anchor_robot=0)
    assert incremental.included_robots == batch.included_robots == (0, 1, 2)
    assert sorted(incremental.used_loop_closures) == list(range(len(swarm.loop_closures)))
    for robot, kfs in batch.poses.items():
        for kf, pose in kfs.items():
            got = incremental.poses[robot][kf]
            assert math.hypot(got[0] - pose[0], got[1] - pose[1]) < 0.05


def test_robot_joins_when_a_loop_closure_reaches_it() -> None:
    swarm = make_synthetic_swarm(robots=2, keyframes=30, loop_closures=3, seed=1)
    mapper = IncrementalMapper(anchor_robot=0)
    for robot in (0, 1):
        edges = swarm.graph.odometry_edges(robot)
        for kf in reversed(range(1, 30)):
            mapper.add_keyframe(robot, kf, edges[kf - 1].odometry, edges[kf - 1].covariance)
    first = mapper.estimate()
    assert first.included_robots == (0,)
    assert first.excluded_robots == (1,)
    assert len(first.poses[0]) == 30
    for lc in swarm.loop_closures:
        mapper.add_loop_closure(lc)
    second = mapper.estimate()
    assert second.included_robots == (0, 1)
    batch = optimise(swarm.graph, swarm.loop_closures, anchor_robot=0)
    assert second.poses[1][29][:2] == pytest.approx(batch.poses[1][29][:2], abs=0.05)


def test_bench_pgo_reports_all_timings_on_a_small_swarm() -> None:
    report = bench_pgo(robots=2, keyframes=40, loop_closures=6)
    for key in ("batch_lm_s", "batch_gnc_s", "isam2_total_s", "isam2_update_mean_s"):
        assert report[key] >= 0.0
    assert report["isam2_updates"] == 40
    assert report["isam2_vs_batch_max_m"] < 0.1
