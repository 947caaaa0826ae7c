"""Calibrate the odometry alphas against the thesis's dead-reckoning RMSE (0.867 m).

Procedure (``bftslam calibrate [--seeds 0 1 ... 7] [--target 0.867]``, the command in
``bftslam.commands.calibrate``):

1. Run the scenario once per seed and keep every keyframe's true pose. The random walk and
   the keyframe times do not depend on the alphas (control and odometry use separate
   generators), so one run per seed serves every candidate alpha.
2. For a candidate ``alphas = k * ALPHA_SHAPE`` re-sample each robot's keyframe odometry with
   the very generator the simulation would use (same ``SeedSequence`` path), dead-reckon from
   the robot's TRUE initial pose, and compute the translation APE RMSE of all 8 robots' keyframes
   after ONE joint SE(2) Umeyama alignment, no scale (``runfiles.ape``).
3. Bisect ``log k`` until the mean RMSE over the seeds matches the target.

The result (defaults in ``simulator.scenario.THESIS_ODOMETRY_ALPHAS``) is recorded in
``CALIBRATION_RESULTS`` and docs/simulator.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from contracts.se2 import Pose2, se2_between, se2_compose
from runfiles.ape import ape
from simulator.odometry import Alphas, sample_odometry
from simulator.scenario import Scenario
from simulator.simulation import Simulation

THESIS_DEAD_RECKONING_RMSE = 0.867
ALPHA_SHAPE: Alphas = (1.0, 1.0, 1.0 / 3.0, 1.0 / 12.0)

CALIBRATION_RESULTS: dict[int, float] = {
    0: 0.940,
    1: 1.007,
    2: 1.061,
    3: 0.915,
    4: 0.671,
    5: 0.908,
    6: 0.717,
    7: 0.717,
}
"""Dead-reckoning RMSE (m) per seed with the default alphas (mean 0.867 m, k = 3.839e-05,
seeds 0-7, thesis scenario, 2400 s); reproduce with ``bftslam calibrate --check --seeds 0 1 2 3
4 5 6 7``."""


def true_keyframes(scenario: Scenario, seed: int) -> tuple[tuple[Pose2, ...], list[list[Pose2]]]:
    """Run ``scenario`` with ``seed``; return the initial poses and each robot's keyframe poses."""
    sim = Simulation(scenario, seed)
    for _ in sim.run():
        pass
    return sim.true_initial_poses, [list(fe.true_poses) for fe in sim.frontend.robots]


def dead_reckoning_rmse(
    initial: Sequence[Pose2], truth: Sequence[Sequence[Pose2]], alphas: Alphas, seed: int
) -> float:
    """APE RMSE (m) of dead reckoning anchored at the true initial poses (one joint alignment).

    Re-samples odometry exactly as ``Simulation(seed)`` does for the same keyframes.
    """
    odometry_ss = np.random.SeedSequence(seed).spawn(4)[1]
    rngs = [np.random.Generator(np.random.PCG64(s)) for s in odometry_ss.spawn(len(truth))]
    est: dict[int, dict[int, Pose2]] = {}
    gt: dict[int, dict[int, Pose2]] = {}
    for robot, poses in enumerate(truth):
        pose = initial[robot]
        est[robot] = {0: pose}
        gt[robot] = {0: poses[0]}
        for k in range(1, len(poses)):
            noisy, _ = sample_odometry(se2_between(poses[k - 1], poses[k]), alphas, rngs[robot])
            pose = se2_compose(pose, noisy)
            est[robot][k] = pose
            gt[robot][k] = poses[k]
    return ape(est, gt).rmse


def calibrate(
    scenario: Scenario, seeds: Sequence[int], target: float, iterations: int = 30
) -> tuple[float, list[float]]:
    """Return ``(k, per-seed RMSE)`` with ``alphas = k * ALPHA_SHAPE`` hitting ``target``."""
    runs = [(seed, *true_keyframes(scenario, seed)) for seed in seeds]

    def rmses(k: float) -> list[float]:
        alphas: Alphas = tuple(k * a for a in ALPHA_SHAPE)  # type: ignore[assignment]
        return [dead_reckoning_rmse(init, truth, alphas, seed) for seed, init, truth in runs]

    lo, hi = math.log(1e-7), math.log(1.0)
    for _ in range(iterations):
        mid = (lo + hi) / 2
        if float(np.mean(rmses(math.exp(mid)))) < target:
            lo = mid
        else:
            hi = mid
    k = math.exp((lo + hi) / 2)
    return k, rmses(k)
