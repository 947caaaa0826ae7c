"""Benchmark of the back end: batch LM (and GNC) vs incremental iSAM2 on a synthetic swarm.

``make_synthetic_swarm`` builds a seeded swarm: robots random-walk in a square arena, odometry is
ground truth perturbed on the right by Gaussian noise (``u_noisy = u * Exp(e)``, first order
``u * e`` for small ``e``; Barfoot 2017, sec. 7.3), loop closures are exact (or noisy)
``inv(P_sender) * P_receiver`` between random keyframes of different robots, the first
``robots - 1`` of them chaining robot ``r`` to ``r + 1`` so that the swarm is connected.

Run: ``python -m bftslam.bench_pgo [robots] [keyframes]``.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

from contracts.se2 import Matrix3, Pose2, se2_between, se2_compose
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph


@dataclass(frozen=True, slots=True)
class SyntheticSwarm:
    """A synthetic swarm: noisy graph, loop closures and the world-frame ground truth.

    ``ground_truth[robot][kf]`` and ``initial_poses[robot]`` (= ``ground_truth[robot][0]``) are
    world-frame poses; the graph's dead reckoning is in each robot's own frame.
    """

    graph: PoseGraph
    loop_closures: list[LoopClosureEdge]
    ground_truth: dict[int, dict[int, Pose2]]
    initial_poses: dict[int, Pose2]


def _diag(sigmas: tuple[float, float, float]) -> Matrix3:
    sx, sy, st = sigmas
    return (sx * sx, 0.0, 0.0, 0.0, sy * sy, 0.0, 0.0, 0.0, st * st)


def make_synthetic_swarm(
    robots: int = 3,
    keyframes: int = 100,
    loop_closures: int = 20,
    *,
    seed: int = 0,
    step: float = 0.5,
    arena: float = 20.0,
    odometry_sigmas: tuple[float, float, float] = (0.02, 0.02, 0.01),
    loop_closure_sigmas: tuple[float, float, float] = (0.0, 0.0, 0.0),
    covariance_sigmas: tuple[float, float, float] = (0.05, 0.05, 0.01),
) -> SyntheticSwarm:
    """Build a seeded synthetic swarm of ``robots`` x ``keyframes`` keyframes.

    Each step moves ``step`` m forward after a heading change ~ N(0, 0.3) rad, turning back
    toward the centre when outside the ``arena`` x ``arena`` square. ``loop_closure_sigmas`` is
    the noise actually added to loop closures (exact by default); ``covariance_sigmas`` is what
    their covariance claims.
    """
    rng = np.random.default_rng(seed)
    half = arena / 2.0
    graph = PoseGraph()
    ground_truth: dict[int, dict[int, Pose2]] = {}
    odo_cov = _diag(odometry_sigmas)
    for robot in range(robots):
        angle = 2.0 * math.pi * robot / max(robots, 1)
        pose: Pose2 = (0.35 * arena * math.cos(angle), 0.35 * arena * math.sin(angle), angle)
        gt = {0: pose}
        graph.add_robot(robot)
        for kf in range(1, keyframes):
            x, y, theta = pose
            turn = float(rng.normal(0.0, 0.3))
            if abs(x) > half or abs(y) > half:
                to_centre = math.atan2(-y, -x)
                turn = math.remainder(to_centre - theta, 2.0 * math.pi) * 0.5
            motion: Pose2 = (step, 0.0, turn)
            pose = se2_compose(pose, motion)
            gt[kf] = pose
            noise = rng.normal(0.0, 1.0, 3) * np.asarray(odometry_sigmas)
            measured = se2_compose(
                se2_between(gt[kf - 1], pose), (float(noise[0]), float(noise[1]), float(noise[2]))
            )
            graph.add_keyframe(robot, kf, measured, odo_cov)
        ground_truth[robot] = gt
    lc_cov = _diag(covariance_sigmas)
    edges: list[LoopClosureEdge] = []
    pairs: list[tuple[int, int]] = [(r, r + 1) for r in range(robots - 1)]
    while len(pairs) < loop_closures and robots > 1:
        a, b = (int(v) for v in rng.choice(robots, size=2, replace=False))
        pairs.append((a, b))
    for sender, receiver in pairs[:loop_closures]:
        ks = int(rng.integers(0, keyframes))
        kr = int(rng.integers(0, keyframes))
        noise = rng.normal(0.0, 1.0, 3) * np.asarray(loop_closure_sigmas)
        transform = se2_compose(
            se2_between(ground_truth[sender][ks], ground_truth[receiver][kr]),
            (float(noise[0]), float(noise[1]), float(noise[2])),
        )
        edges.append(LoopClosureEdge(sender, ks, receiver, kr, transform, lc_cov))
    initial = {r: ground_truth[r][0] for r in range(robots)}
    return SyntheticSwarm(graph, edges, ground_truth, initial)


def bench_pgo(
    robots: int = 8, keyframes: int = 600, loop_closures: int = 200, seed: int = 0
) -> dict[str, float | int]:
    """Time batch LM, batch GNC and incremental iSAM2 on one synthetic swarm.

    The incremental run replays the swarm in time order: at step ``k`` every robot adds its
    keyframe ``k`` and the loop closures whose both keyframes are ``<= k`` arrive; one iSAM2
    update per step. Times in seconds (wall clock, ``time.perf_counter``).
    """
    from node.mapping.incremental import IncrementalMapper
    from node.mapping.pgo import optimise

    swarm = make_synthetic_swarm(robots, keyframes, loop_closures, seed=seed)
    batch = optimise(swarm.graph, swarm.loop_closures, anchor_robot=0)
    gnc = optimise(swarm.graph, swarm.loop_closures, anchor_robot=0, robust="gnc")

    arrivals: dict[int, list[LoopClosureEdge]] = {}
    for lc in swarm.loop_closures:
        arrivals.setdefault(max(lc.sender_keyframe, lc.receiver_keyframe), []).append(lc)
    mapper = IncrementalMapper(anchor_robot=0)
    start = time.perf_counter()
    for kf in range(keyframes):
        for robot in range(robots):
            edges = swarm.graph.odometry_edges(robot)
            if kf == 0:
                mapper.graph.add_robot(robot)
            else:
                edge = edges[kf - 1]
                mapper.add_keyframe(robot, kf, edge.odometry, edge.covariance)
        for lc in arrivals.get(kf, []):
            mapper.add_loop_closure(lc)
        mapper.update()
    final = mapper.estimate()
    total = time.perf_counter() - start
    times = mapper.update_times_s
    max_dev = max(
        math.hypot(p[0] - q[0], p[1] - q[1])
        for r, kfs in batch.poses.items()
        for kf, p in kfs.items()
        for q in (final.poses[r][kf],)
    )
    return {
        "robots": robots,
        "keyframes": keyframes,
        "loop_closures": len(swarm.loop_closures),
        "batch_lm_s": batch.wall_time_s,
        "batch_lm_iterations": batch.iterations or 0,
        "batch_gnc_s": gnc.wall_time_s,
        "isam2_total_s": total,
        "isam2_updates": len(times),
        "isam2_update_mean_s": statistics.fmean(times),
        "isam2_update_max_s": max(times),
        "isam2_vs_batch_max_m": max_dev,
    }


def main(argv: list[str] | None = None) -> int:
    """Print ``bench_pgo`` as JSON."""
    args = sys.argv[1:] if argv is None else argv
    robots = int(args[0]) if args else 8
    keyframes = int(args[1]) if len(args) > 1 else 600
    print(json.dumps(bench_pgo(robots, keyframes), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
