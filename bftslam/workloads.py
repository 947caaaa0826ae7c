"""Synthetic loop-closure workloads for benchmarks and tests (seeded, no simulator needed).

Robots meet pairwise at scenes at random; each meeting is oriented by the contract's sender
election and measured from true anchor poses with Gaussian noise; Byzantine senders add an
offset. This is the contract's input without the physics.
"""

from __future__ import annotations

import numpy as np

from contracts import LoopClosureProposal, elect_sender
from contracts.election import Edge
from contracts.se2 import se2_between

NOISE_XY = 0.05
NOISE_THETA = 0.01
COVARIANCE = (NOISE_XY**2, 0.0, 0.0, 0.0, NOISE_XY**2, 0.0, 0.0, 0.0, NOISE_THETA**2)


def random_meetings(
    n_proposals: int,
    robots: int,
    scenes: int,
    seed: int = 0,
    byzantine: frozenset[int] = frozenset(),
    offset: float = 9.0,
) -> list[LoopClosureProposal]:
    """Return ``n_proposals`` proposals from random pairwise meetings (duplicates skipped).

    Each robot has one anchor keyframe per scene, at a random pose within 2 m of the scene.
    Pairs are drawn uniformly; a pair already measured at that scene is skipped, so
    ``n_proposals`` must not exceed ``scenes * robots * (robots - 1) / 2``.
    """
    capacity = scenes * robots * (robots - 1) // 2
    if n_proposals > capacity:
        raise ValueError(f"at most {capacity} distinct meetings with these sizes")
    rng = np.random.default_rng(seed)
    radius = 2.0 * np.sqrt(rng.uniform(size=(scenes, robots)))
    angle = rng.uniform(-np.pi, np.pi, size=(scenes, robots))
    heading = rng.uniform(-np.pi, np.pi, size=(scenes, robots))
    edges: dict[int, list[Edge]] = {s: [] for s in range(scenes)}
    met: set[tuple[int, int, int]] = set()
    out: list[LoopClosureProposal] = []
    while len(out) < n_proposals:
        scene = int(rng.integers(scenes))
        a, b = (int(x) for x in rng.choice(robots, size=2, replace=False))
        key = (scene, min(a, b), max(a, b))
        if key in met:
            continue
        met.add(key)
        kf = scene  # anchor keyframe id of every robot at this scene
        tail, head = elect_sender((a, kf), (b, kf), edges[scene])
        edges[scene].append((tail, head))
        sender, receiver = tail[0], head[0]

        def pose(robot: int, scene: int = scene) -> tuple[float, float, float]:
            return (
                float(radius[scene, robot] * np.cos(angle[scene, robot])),
                float(radius[scene, robot] * np.sin(angle[scene, robot])),
                float(heading[scene, robot]),
            )

        dx, dy, dtheta = se2_between(pose(sender), pose(receiver))
        noise = rng.normal(0.0, [NOISE_XY, NOISE_XY, NOISE_THETA])
        dx, dy, dtheta = dx + noise[0], dy + noise[1], dtheta + noise[2]
        if sender in byzantine:
            dx += offset
            dy += offset
        out.append(
            LoopClosureProposal(
                scene=f"s{scene}",
                sender=sender,
                sender_keyframe=kf,
                receiver=receiver,
                receiver_keyframe=kf,
                transform=(float(dx), float(dy), float(dtheta)),
                covariance=COVARIANCE,
            )
        )
    return out
