"""Umeyama alignment and joint-alignment APE."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contracts.se2 import Pose2, se2_compose
from runfiles.ape import ApeStats, align_poses, ape, umeyama_se2


def random_trajectories(
    rng: np.random.Generator, robots: int = 3, keyframes: int = 50
) -> dict[int, dict[int, Pose2]]:
    out: dict[int, dict[int, Pose2]] = {}
    for robot in range(robots):
        pose: Pose2 = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), 0.0)
        kfs = {0: pose}
        for kf in range(1, keyframes):
            pose = se2_compose(pose, (0.5, 0.0, float(rng.normal(0.0, 0.3))))
            kfs[kf] = pose
        out[robot] = kfs
    return out


def rotation(theta: float) -> np.ndarray:
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


@settings(max_examples=40, deadline=None)
@given(
    theta=st.floats(-math.pi, math.pi),
    tx=st.floats(-100, 100),
    ty=st.floats(-100, 100),
    scale=st.floats(0.2, 5.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_umeyama_recovers_a_known_similarity(
    theta: float, tx: float, ty: float, scale: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    est = rng.uniform(-10, 10, (20, 2))
    r_true = rotation(theta)
    gt = scale * est @ r_true.T + np.array([tx, ty])
    r, t, s = umeyama_se2(est, gt, with_scale=True)
    assert np.allclose(r, r_true, atol=1e-8)
    assert np.allclose(t, [tx, ty], atol=1e-6)
    assert s == pytest.approx(scale, rel=1e-9)
    r1, _, s1 = umeyama_se2(est, scale * est @ r_true.T, with_scale=False)
    assert s1 == 1.0
    assert np.linalg.det(r1) == pytest.approx(1.0)


def test_umeyama_never_returns_a_reflection() -> None:
    est = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [3.0, 1.0]])
    mirrored = est * np.array([1.0, -1.0])
    r, _, _ = umeyama_se2(est, mirrored)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_umeyama_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError):
        umeyama_se2(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError):
        umeyama_se2(np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError):
        umeyama_se2(np.zeros((3, 2)), np.ones((3, 2)), with_scale=True)


def test_ape_of_a_rigidly_moved_copy_is_zero() -> None:
    gt = random_trajectories(np.random.default_rng(0))
    moved = align_poses(gt, rotation(1.1), [4.0, -2.0])
    result = ape(moved, gt)
    assert result.matched == 150
    assert result.stats.rmse == pytest.approx(0.0, abs=1e-9)
    assert result.stats.max == pytest.approx(0.0, abs=1e-9)
    assert set(result.per_robot) == {0, 1, 2}
    assert result.aligned[1][7] == pytest.approx(gt[1][7], abs=1e-9)
    assert ape(gt, gt, align=False).stats.max == 0.0


def test_ape_with_scale_absorbs_a_scaled_copy() -> None:
    gt = random_trajectories(np.random.default_rng(1))
    scaled = align_poses(gt, rotation(-0.4), [1.0, 2.0], 0.5)
    assert ape(scaled, gt, with_scale=True).stats.rmse == pytest.approx(0.0, abs=1e-9)
    assert ape(scaled, gt).stats.rmse > 0.5


def test_joint_alignment_sees_a_misplaced_robot_per_robot_alignment_hides_it() -> None:
    gt = random_trajectories(np.random.default_rng(2))
    est = {r: dict(kfs) for r, kfs in gt.items()}
    est[2] = align_poses({2: gt[2]}, rotation(0.3), [9.0, 9.0])[2]
    joint = ape(est, gt)
    per_robot = {r: ape({r: est[r]}, {r: gt[r]}) for r in gt}
    assert all(res.stats.rmse == pytest.approx(0.0, abs=1e-9) for res in per_robot.values())
    assert joint.stats.rmse > 3.0
    assert joint.per_robot[2].rmse > joint.per_robot[0].rmse > 0.0


def test_ape_matches_only_common_keyframes_and_reports_unmatched_robots() -> None:
    gt = random_trajectories(np.random.default_rng(3))
    est = {0: {k: gt[0][k] for k in range(10, 30)}, 1: dict(gt[1]), 9: {0: (0.0, 0.0, 0.0)}}
    result = ape(est, gt)
    assert result.matched == 70
    assert result.per_robot[0].count == 20
    assert result.unmatched_robots == (2,)
    with pytest.raises(ValueError):
        ape({5: {0: (0.0, 0.0, 0.0)}}, gt)


def test_ape_stats_definitions() -> None:
    stats = ApeStats.of([3.0, 4.0, 0.0, 1.0])
    assert stats.rmse == pytest.approx(math.sqrt(26.0 / 4.0))
    assert (stats.mean, stats.median, stats.min, stats.max, stats.count) == (2.0, 2.0, 0.0, 4.0, 4)
    assert stats.std == pytest.approx(math.sqrt(2.5))
    assert math.isnan(ApeStats.of([]).rmse)
