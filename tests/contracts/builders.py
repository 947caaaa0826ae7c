"""Scenario builders for contract tests: honest and Byzantine proposals from ground truth."""

from __future__ import annotations

import numpy as np

from contracts import LoopClosureProposal
from contracts.se2 import Pose2, se2_between

NOISE_COVARIANCE = (0.05**2, 0.0, 0.0, 0.0, 0.05**2, 0.0, 0.0, 0.0, 0.01**2)


def scene_poses(rng: np.random.Generator, robots: list[int], centre=(0.0, 0.0)) -> dict[int, Pose2]:
    """World poses of each robot's anchor keyframe near a scene centre (within 2 m)."""
    out = {}
    for robot in robots:
        radius = 2.0 * np.sqrt(rng.uniform())
        angle = rng.uniform(-np.pi, np.pi)
        out[robot] = (
            centre[0] + radius * np.cos(angle),
            centre[1] + radius * np.sin(angle),
            float(rng.uniform(-np.pi, np.pi)),
        )
    return out


def measure(
    rng: np.random.Generator | None,
    scene: str,
    sender: int,
    receiver: int,
    poses: dict[int, Pose2],
    keyframe_of: dict[int, int] | None = None,
    sigma_xy: float = 0.05,
    sigma_theta: float = 0.01,
    offset: tuple[float, float] = (0.0, 0.0),
    covariance: bool = True,
) -> LoopClosureProposal:
    """A loop closure ``sender -> receiver`` from true poses, with noise and an attack offset."""
    dx, dy, dtheta = se2_between(poses[sender], poses[receiver])
    if rng is not None:
        dx += rng.normal(0.0, sigma_xy)
        dy += rng.normal(0.0, sigma_xy)
        dtheta += rng.normal(0.0, sigma_theta)
    kf = keyframe_of or {}
    return LoopClosureProposal(
        scene=scene,
        sender=sender,
        sender_keyframe=kf.get(sender, 10 * sender),
        receiver=receiver,
        receiver_keyframe=kf.get(receiver, 10 * receiver),
        transform=(float(dx + offset[0]), float(dy + offset[1]), float(dtheta)),
        covariance=NOISE_COVARIANCE if covariance else None,
    )
