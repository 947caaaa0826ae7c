"""Cross-check of APE against evo on random trajectories exchanged as TUM files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from evo.core import metrics
from evo.tools import file_interface

from contracts.se2 import Pose2, se2_compose
from runfiles.ape import ape
from runfiles.export import read_tum, write_tum

STATS = ("rmse", "mean", "median", "std", "min", "max")


def make_pair(seed: int) -> tuple[dict[int, dict[int, Pose2]], dict[int, dict[int, Pose2]]]:
    """Ground truth of 3 robots and a noisy, rotated, shifted estimate of it."""
    rng = np.random.default_rng(seed)
    gt: dict[int, dict[int, Pose2]] = {}
    est: dict[int, dict[int, Pose2]] = {}
    frame: Pose2 = (float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20)), 2.0)
    for robot in range(3):
        pose: Pose2 = (float(rng.uniform(-8, 8)), float(rng.uniform(-8, 8)), 0.0)
        gt[robot], est[robot] = {}, {}
        drift: Pose2 = (0.0, 0.0, 0.0)
        for kf in range(60):
            gt[robot][kf] = pose
            dx, dy, dt = (float(v) for v in rng.normal(0.0, [0.03, 0.03, 0.005]))
            drift = se2_compose(drift, (dx, dy, dt))
            est[robot][kf] = se2_compose(frame, se2_compose(pose, drift))
            pose = se2_compose(pose, (0.4, 0.0, float(rng.normal(0.0, 0.3))))
    return est, gt


def write_joint(path: Path, poses: dict[int, dict[int, Pose2]]) -> None:
    """All robots in one TUM file; stamp = 1000 * robot + keyframe (unique)."""
    stamps = [1000.0 * r + k for r in sorted(poses) for k in sorted(poses[r])]
    write_tum(path, stamps, [poses[r][k] for r in sorted(poses) for k in sorted(poses[r])])


def read_joint(path: Path) -> dict[int, dict[int, Pose2]]:
    stamps, poses = read_tum(path)
    out: dict[int, dict[int, Pose2]] = {}
    for stamp, pose in zip(stamps, poses, strict=True):
        out.setdefault(int(stamp // 1000), {})[round(stamp % 1000)] = pose
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("with_scale", [False, True])
def test_ape_matches_evo(tmp_path: Path, seed: int, with_scale: bool) -> None:
    est, gt = make_pair(seed)
    write_joint(tmp_path / "est.tum", est)
    write_joint(tmp_path / "gt.tum", gt)

    traj_est = file_interface.read_tum_trajectory_file(tmp_path / "est.tum")
    traj_ref = file_interface.read_tum_trajectory_file(tmp_path / "gt.tum")
    traj_est.align(traj_ref, correct_scale=with_scale)
    evo_ape = metrics.APE(metrics.PoseRelation.translation_part)
    evo_ape.process_data((traj_ref, traj_est))
    expected = evo_ape.get_all_statistics()

    ours = ape(read_joint(tmp_path / "est.tum"), read_joint(tmp_path / "gt.tum"), with_scale)
    assert ours.matched == traj_ref.num_poses == 180
    for name in STATS:
        assert getattr(ours.stats, name) == pytest.approx(expected[name], abs=1e-6), name
    assert expected["rmse"] > 0.01
