"""One experiment run: a seeded in-process swarm, evaluated from the observer node in every mode.

``run_one(spec)`` builds the ``RunConfig`` (dev genesis with the spec's security threshold,
the last ``byzantine`` robots running ``attack``), runs it on the in-memory bus with periodic
PGO off (only the end-of-run map is scored), then for each mode of ``spec.modes``:

- ``secured`` / ``contract-only`` / ``gnc`` / ``unsecured`` (``node.runtime.config.Mode``):
  ``NodeRuntime.optimise_map(mode)`` on the observer (robot 0, the lowest honest id), exactly
  what a node in that mode publishes at ``finish``;
- ``deadreckoning``: every robot's own odometry composed from its true initial pose (no loop
  closures, no optimisation).

and scores it with ``bftslam.evaluation.run.evaluate`` (the evaluation of recorded swarms): one
joint SE(2) alignment, coverage, loop-closure statistics, reputation. The result holds one
``summary`` per mode, with no wall-clock values, so a seed reproduces it bit for bit. With
``spec.faults`` every summary carries the run's ``faults`` section
(``bftslam.evaluation.faults``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, replace
from typing import Any

from bftslam.evaluation.run import RunData, evaluate, ingest
from bftslam.experiment.suite import RunSpec
from bftslam.inprocess import InProcessResult, run_in_process
from bftslam.run_config import RunConfig
from contracts import ContractParams, Status
from contracts.se2 import se2_between, se2_compose
from node.documents import Estimate, PoseRow, RunInfo
from node.mapping.pose_graph import LoopClosureEdge
from node.runtime import Mode, NodeRuntime
from runfiles.summary import RunSummary

OBSERVER = 0
"""The node whose map is scored: robot 0 is honest in every suite (Byzantines are the last
ids)."""

_EVALUATED_TOPICS = ("/groundtruth", "/sensor")


@dataclass(frozen=True)
class RunOutcome:
    """``summaries[mode]`` (evaluation summary, deterministic), ``maps[mode]`` (observer's poses
    ``robot -> [[kf, x, y, theta], ...]``), ground truth in the same shape, and timings (wall
    seconds of the simulation and of the whole run, CPU seconds of the whole run)."""

    spec: RunSpec
    summaries: dict[str, RunSummary]
    maps: dict[str, dict[str, list[list[float]]]]
    ground_truth: dict[str, list[list[float]]]
    sim_wall_s: float
    wall_s: float
    cpu_s: float = 0.0


def run_config(spec: RunSpec) -> RunConfig:
    """The in-process swarm of ``spec`` (periodic PGO off; the observer optimises at the end;
    run with ``reuse_simulation``: the runs of one seed share one simulation of the world)."""
    # Nothing reads maps or statuses during an experiment run: the observer's map and status
    # are computed once at the end.
    overrides: dict[str, Any] = {
        "pgo_interval_s": float("inf"),
        "pgo_on_finish": False,
        "status_interval_s": float("inf"),
        "full_status_interval_s": float("inf"),
    }
    if spec.initial_loop_closures:
        overrides["prior_loop_closures"] = initial_loop_closures(spec)
    return RunConfig(
        scenario=spec.scenario,
        byzantine=spec.byzantine_ids,
        attack=None if spec.attack == "none" else spec.attack,
        seed=spec.seed,
        duration_s=spec.duration_s,
        swarm=f"exp{spec.seed}",
        node_overrides=overrides,
        contract=ContractParams(security_threshold=spec.security_threshold),
        faults=spec.faults,
    )


def initial_loop_closures(spec: RunSpec) -> tuple[LoopClosureEdge, ...]:
    """The thesis's artificial loop closure from robot 0's first keyframe to each honest robot's
    (its true relative pose, default loop-closure noise)."""
    poses = spec.scenario.initial_poses
    if not poses:
        return ()
    byzantine = set(spec.byzantine_ids)
    return tuple(
        LoopClosureEdge(0, 0, r, 0, se2_between(poses[0], poses[r]))
        for r in range(1, spec.robots)
        if r not in byzantine
    )


def run_one(spec: RunSpec) -> RunOutcome:
    """Run ``spec`` and evaluate it in each of its modes (a dataset study replays its pose
    graph instead: ``bftslam.experiment.dataset.run_dataset``)."""
    if spec.dataset is not None:
        from bftslam.experiment.dataset import run_dataset

        return run_dataset(spec)
    start, cpu_start = time.perf_counter(), time.process_time()
    data = RunData(path=_virtual_path(spec))

    def tap(key: str, payload: bytes, t: float) -> None:
        if key.endswith(_EVALUATED_TOPICS):
            ingest(data, key, round(t * 1e9), json.loads(payload))

    result = run_in_process(run_config(spec), tap=tap, reuse_simulation=True)
    sim_wall = time.perf_counter() - start
    observer = result.nodes[OBSERVER]
    run = RunInfo(
        robots=spec.robots,
        byzantine=tuple(spec.byzantine_ids),
        attack=spec.attack,
        duration_s=spec.duration_s,
        seed=spec.seed,
    )
    data.fault_report = result.faults
    data.full_status[OBSERVER] = observer.documents.status(full=True)
    data.last_status = {r: n.documents.status(full=False) for r, n in sorted(result.nodes.items())}
    summaries: dict[str, RunSummary] = {}
    maps: dict[str, dict[str, list[list[float]]]] = {}
    harmful, harmful_not_chance = harmful_byzantine_closures(
        observer, result, set(spec.byzantine_ids)
    )
    for mode in spec.modes:
        document = _estimate(mode, observer, result)
        data.estimates[OBSERVER] = document
        data.run = replace(run, mode=mode)
        summary = evaluate(data, OBSERVER).summary
        lcs = replace(
            summary.loop_closures,
            byzantine_validated_harmful=harmful,
            byzantine_validated_harmful_not_chance=harmful_not_chance,
        )
        summaries[mode] = replace(summary, loop_closures=lcs)
        maps[mode] = {
            str(robot): [list(row) for row in rows] for robot, rows in document.poses.items()
        }
    truth = {
        str(r): [[kf, *pose] for kf, pose in sorted(kfs.items())]
        for r, kfs in sorted(data.ground_truth.items())
    }
    return RunOutcome(
        spec,
        summaries,
        maps,
        truth,
        sim_wall,
        time.perf_counter() - start,
        time.process_time() - cpu_start,
    )


def harmful_byzantine_closures(
    observer: NodeRuntime, result: InProcessResult, byzantine: set[int]
) -> tuple[int, int]:
    """Validated loop closures of Byzantine senders that are wrong: their transform differs from
    the true ``inv(P_sender) * P_receiver`` by more than the contract's gate (translation or
    rotation tolerance). A Byzantine closure within the gate (a random offset near zero) is
    as good as an honest one. Returns ``(harmful, harmful and not only in chance triangles)``;
    a chance triangle has two or more Byzantine senders."""
    truth = result.simulation.keyframe_ground_truth
    params = observer.genesis.contract_params
    count = not_chance = 0
    for record in observer.ledger.state.contract.records:
        p = record.proposal
        if record.status is not Status.VALIDATED or p.sender not in byzantine:
            continue
        sender_pose = truth.get(p.sender, {}).get(p.sender_keyframe)
        receiver_pose = truth.get(p.receiver, {}).get(p.receiver_keyframe)
        if sender_pose is None or receiver_pose is None:
            count += 1
            continue
        ex, ey, eth = se2_between(se2_between(sender_pose, receiver_pose), p.transform)
        if (
            math.hypot(ex, ey) > params.translation_tolerance
            or abs(eth) > params.rotation_tolerance
        ):
            count += 1
            if not all(len(robots & byzantine) >= 2 for robots in record.robot_sets):
                not_chance += 1
    return count, not_chance


def _estimate(mode: str, observer: NodeRuntime, result: InProcessResult) -> Estimate:
    if mode == "deadreckoning":
        return _dead_reckoning(observer, result)
    node_mode: Mode = mode  # type: ignore[assignment]
    estimate, edges = observer.optimise_map(node_mode)
    return observer.documents.estimate(estimate, edges, node_mode, final=True)


def _dead_reckoning(observer: NodeRuntime, result: InProcessResult) -> Estimate:
    """Every robot's odometry from its true initial pose: ``T_world(kf) = P0 * odom(kf)``."""
    sim = result.simulation
    initial = sim.true_initial_poses
    poses = {
        robot: tuple(
            PoseRow(kf, *se2_compose(initial[robot], pose)) for kf, pose in sorted(kfs.items())
        )
        for robot, kfs in sorted(sim.keyframe_odometry.items())
    }
    return Estimate(
        robot=observer.robot,
        t=observer.now,
        mode="deadreckoning",
        anchor=None,
        poses=poses,
        included=tuple(sorted(poses)),
        excluded=(),
        loop_closures=(),
        final=True,
    )


def _virtual_path(spec: RunSpec) -> Any:
    from pathlib import Path

    return Path(f"<in-process {spec.run_id}>")
