"""Evaluate one recorded run (an MCAP file of ``bftslam record``) from one node's point of view.

Inputs read from the recording (``runfiles.recording.read_run``), ``<p>`` = ``bftslam/<swarm>``:

- ``<p>/run``: run metadata (``node.documents.RunInfo``); the last one wins.
- ``<p>/control``: the ``finish`` command carries the run's elapsed wall time ``wall_s``.
- ``<p>/groundtruth``: ``GroundTruth`` messages with a keyframe give the true keyframe poses.
- ``<p>/robot/<id>/sensor``: ``KeyframeMsg`` (odometry, for the g2o export) and
  ``LoopClosureMeasurement`` (measurement time ``t``, for the validation latency).
- ``<p>/robot/<node>/estimate``: the node's last optimised map (``node.documents.Estimate``).
- ``<p>/robot/<id>/status``: the evaluated node's last status with ``"full": true`` (loop
  closures, reputation, balances) and every node's last status (chain agreement, counters),
  each a ``node.documents.NodeStatus``; one that does not parse is skipped and counted.
- faults: when the run metadata has ``faults`` (``{"schedule": [...], "injected": [...]}``, from
  ``bftslam swarm``), every status (heads, validated loop closures) and every
  ``<p>/robot/<id>/block`` feed a ``FaultTimeline`` and the summary gets its ``faults`` section
  (``bftslam.evaluation.faults``); an in-process run sets ``RunData.fault_report`` itself.

``evaluate`` computes the summary (APE with ONE joint SE(2) Umeyama alignment over every robot
of the node's map, ``runfiles.ape``); ``write_outputs`` writes ``summary.json``, TUM
trajectories, the g2o graph and PNG plots. A missing input raises ``RunDataError`` whose one-line
message names the topic.
"""

from __future__ import annotations

import re
import statistics
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError

from bftslam.evaluation.faults import FaultTimeline
from contracts.se2 import Pose2, se2_compose, wrap_angle
from node import messages
from node.documents import Estimate, LoopClosureRecord, NodeStatus, RunInfo
from node.errors import DecodeError
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from runfiles.ape import ApeResult, ApeStats, align_poses, ape
from runfiles.export import write_g2o, write_json, write_tum
from runfiles.recording import read_run
from runfiles.summary import (
    ApeSummary,
    ChainSummary,
    Coverage,
    DeadReckoningSummary,
    LatencyStats,
    LoopClosureSummary,
    RecordingSummary,
    RunSummary,
)

Trajectories = dict[int, dict[int, Pose2]]
LoopClosureKey = tuple[str, int, int, int, int]
"""``(scene, sender, sender_keyframe, receiver, receiver_keyframe)``."""

_TOPIC = re.compile(r"^bftslam/([A-Za-z0-9_-]{1,64})/(?:robot/(\d{1,5})/)?([a-z_]+)$")


class RunDataError(ValueError):
    """A recording that lacks (or has a malformed) input; one line naming the topic."""


@dataclass
class RunData:
    """What ``evaluate`` needs from a recording (``load_run``).

    ``ground_truth[robot][kf]`` true pose, ``gt_stamps[robot][kf]`` its time (s);
    ``keyframes[robot][kf]`` the ``KeyframeMsg``; ``measurements`` the first
    ``LoopClosureMeasurement`` per ``LoopClosureKey``; ``estimates`` / ``last_status`` /
    ``full_status`` the last of each per robot; ``skipped`` counts messages left out by reason.
    """

    path: Path
    swarm: str = ""
    run: RunInfo | None = None
    finish: dict[str, Any] | None = None
    ground_truth: Trajectories = field(default_factory=dict)
    gt_stamps: dict[int, dict[int, float]] = field(default_factory=dict)
    keyframes: dict[int, dict[int, messages.KeyframeMsg]] = field(default_factory=dict)
    measurements: dict[LoopClosureKey, messages.LoopClosureMeasurement] = field(
        default_factory=dict
    )
    estimates: dict[int, Estimate] = field(default_factory=dict)
    last_status: dict[int, NodeStatus] = field(default_factory=dict)
    full_status: dict[int, NodeStatus] = field(default_factory=dict)
    robots_seen: set[int] = field(default_factory=set)
    messages: int = 0
    first_log_ns: int | None = None
    last_log_ns: int | None = None
    skipped: Counter[str] = field(default_factory=Counter)
    timeline: FaultTimeline = field(default_factory=lambda: FaultTimeline(lag_blocks=1))
    fault_report: dict[str, Any] | None = None

    def topic(self, name: str, robot: int | None = None) -> str:
        """The key of ``name`` (of ``robot``) in this recording's swarm, for messages."""
        swarm = self.swarm or "<swarm>"
        return (
            f"bftslam/{swarm}/{name}" if robot is None else f"bftslam/{swarm}/robot/{robot}/{name}"
        )


def _parse_message(record: dict[str, Any]) -> messages.Message:
    body = dict(record)
    kind = body.pop("type", None)
    body.pop("v", None)
    for name in messages.SEAL_FIELDS:  # the simulator's seal: evaluation reads, never acts
        body.pop(name, None)
    cls = messages.MESSAGE_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise DecodeError(f"unknown message type {kind!r:.40}")
    return cls.from_json(body)


def load_run(path: str | Path) -> RunData:
    """Read a recording into ``RunData``; raise ``RunDataError`` when it cannot be read."""
    p = Path(path)
    if not p.is_file():
        raise RunDataError(f"{p}: no such file")
    data = RunData(path=p)
    try:
        for topic, log_ns, record in read_run(p):
            ingest(data, topic, log_ns, record)
    except (OSError, ValueError, McapError) as exc:
        if isinstance(exc, RunDataError):
            raise
        raise RunDataError(f"{p}: cannot read the recording: {exc}") from None
    return data


def ingest(data: RunData, topic: str, log_ns: int, record: dict[str, Any]) -> None:
    """Add one recorded message (``topic``, log time, decoded JSON record) to ``data``."""
    data.messages += 1
    data.first_log_ns = log_ns if data.first_log_ns is None else min(data.first_log_ns, log_ns)
    data.last_log_ns = log_ns if data.last_log_ns is None else max(data.last_log_ns, log_ns)
    match = _TOPIC.match(topic)
    if match is None:
        data.skipped["unknown_topic"] += 1
        return
    if "undecodable" in record:
        data.skipped[f"undecodable:{record['undecodable']}"] += 1
        return
    swarm, robot_text, name = match.groups()
    robot = None if robot_text is None else int(robot_text)
    if robot is not None:
        data.robots_seen.add(robot)
    if name == "run" and robot is None:
        try:
            data.run = RunInfo.from_json(record)
        except DecodeError:
            data.skipped["invalid:run"] += 1
            return
        data.swarm = swarm
    elif name == "control" and robot is None:
        if record.get("command") == "finish":
            data.finish = record
    elif name == "groundtruth" and robot is None:
        _ingest_message(data, record, "groundtruth")
    elif name == "sensor" and robot is not None:
        _ingest_message(data, record, "sensor")
    elif name == "estimate" and robot is not None:
        try:
            data.estimates[robot] = Estimate.from_json(record)
        except DecodeError:
            data.skipped["invalid:estimate"] += 1
    elif name == "status" and robot is not None:
        try:
            status = NodeStatus.from_json(record)
        except DecodeError:
            data.skipped["invalid:status"] += 1
            return
        data.last_status[robot] = status
        if status.full:
            data.full_status[robot] = status
        _ingest_fault_status(data.timeline, robot, status)
    elif name == "block" and robot is not None:
        _ingest_fault_block(data.timeline, record)


def _ingest_fault_status(timeline: FaultTimeline, robot: int, status: NodeStatus) -> None:
    """A status's head (and validated loop closures, when full) for the faults section."""
    reorgs = status.counters.get("reorgs", 0)
    depth = status.counters.get("reorg_depth_max", 0)
    head = status.head
    t = float(status.t)
    timeline.head(t, robot, head.hash, head.height, status.state_root, reorgs, depth)
    if status.full and status.loop_closures is not None:
        keys = [e.key for e in status.loop_closures if e.status == "validated"]
        timeline.validated(t, robot, keys, reorgs)


def _ingest_fault_block(timeline: FaultTimeline, block: Mapping[str, Any]) -> None:
    hash_, parent, height = block.get("hash"), block.get("parent_hash"), block.get("height")
    txs = block.get("transactions")
    if not (isinstance(hash_, str) and isinstance(parent, str) and isinstance(height, int)):
        return
    tx_ids = [
        tx["tx_id"]
        for tx in (txs if isinstance(txs, list) else [])
        if isinstance(tx, Mapping) and isinstance(tx.get("tx_id"), str)
    ]
    timeline.block(hash_, parent, height, tx_ids)


def _ingest_message(data: RunData, record: dict[str, Any], topic: str) -> None:
    try:
        msg = _parse_message(record)
    except (DecodeError, KeyError, TypeError) as exc:
        data.skipped[f"invalid:{topic}"] += 1
        del exc
        return
    if isinstance(msg, messages.GroundTruth):
        data.robots_seen.add(msg.robot)
        if msg.keyframe is not None:
            data.ground_truth.setdefault(msg.robot, {})[msg.keyframe] = msg.pose
            data.gt_stamps.setdefault(msg.robot, {})[msg.keyframe] = msg.t
    elif isinstance(msg, messages.KeyframeMsg):
        data.keyframes.setdefault(msg.robot, {}).setdefault(msg.keyframe, msg)
    elif isinstance(msg, messages.LoopClosureMeasurement):
        key = (msg.scene, msg.sender, msg.sender_keyframe, msg.receiver, msg.receiver_keyframe)
        data.measurements.setdefault(key, msg)


# -- parsing the node's JSON -----------------------------------------------------------------


def estimate_poses(estimate: Estimate) -> Trajectories:
    """The estimate's poses as trajectories (``theta`` wrapped)."""
    return {
        robot: {kf: (float(x), float(y), wrap_angle(theta)) for kf, x, y, theta in rows}
        for robot, rows in estimate.poses.items()
    }


def _latency(values: list[float]) -> LatencyStats:
    if not values:
        return LatencyStats(median=None, mean=None, max=None, count=0)
    return LatencyStats(
        median=statistics.median(values),
        mean=statistics.fmean(values),
        max=max(values),
        count=len(values),
    )


def _ape_summary(stats: ApeStats | None) -> ApeSummary:
    if stats is None:
        return ApeSummary.empty()
    return ApeSummary(
        rmse=stats.rmse,
        mean=stats.mean,
        median=stats.median,
        std=stats.std,
        min=stats.min,
        max=stats.max,
        count=stats.count,
    )


# -- evaluation ------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunEvaluation:
    """The result of ``evaluate``: ``summary`` (the JSON of ``summary.json``), the joint APE
    ``ape`` over every robot of the node's map (``ape_honest`` over honest robots, ``None`` when
    fewer than 2 honest keyframes match), the node's raw ``estimate`` poses and the loop closures
    its map used (``loop_closures``, for g2o)."""

    node: int
    summary: RunSummary
    ape: ApeResult
    ape_honest: ApeResult | None
    estimate: Trajectories
    loop_closures: tuple[LoopClosureEdge, ...]


def default_node(data: RunData) -> int:
    """The lowest-id honest robot of the recording."""
    run = _require_run(data)
    byzantine = set(run.byzantine)
    honest = sorted((data.robots_seen | set(data.ground_truth)) - byzantine)
    if not honest:
        raise RunDataError(f"{data.path}: no honest robot in the recording")
    return honest[0]


def _require_run(data: RunData) -> RunInfo:
    if data.run is None:
        raise RunDataError(f"{data.path}: no run metadata ({data.topic('run')})")
    return data.run


def _estimate_loop_closures(data: RunData, estimate: Estimate) -> tuple[LoopClosureEdge, ...]:
    """Edges of the estimate's loop closures, with the measured covariance when recorded."""
    covariances = {
        (m.sender, m.sender_keyframe, m.receiver, m.receiver_keyframe): m.covariance
        for m in data.measurements.values()
    }
    return tuple(
        LoopClosureEdge(s, skf, r, rkf, (dx, dy, dth), covariances.get((s, skf, r, rkf)))
        for s, skf, r, rkf, dx, dy, dth in estimate.loop_closures
    )


def _loop_closure_summary(
    data: RunData, status: NodeStatus, byzantine: set[int]
) -> tuple[LoopClosureSummary, dict[int, int]]:
    entries = status.loop_closures or ()
    validated = [e for e in entries if e.status == "validated"]
    refused = [e for e in entries if e.status == "refused"]
    byz = [e for e in entries if e.sender in byzantine]
    byz_validated = [e for e in validated if e.sender in byzantine]

    def multi(entry: LoopClosureRecord) -> bool:
        sets = entry.robot_sets
        return bool(sets) and all(len(set(s) & byzantine) >= 2 for s in sets)

    latencies: list[float] = []
    for e in validated:
        measurement = data.measurements.get(e.key)
        if measurement is not None and e.validated_t is not None:
            latencies.append(float(e.validated_t) - measurement.t)
    levels: Counter[int] = Counter(e.security_level for e in validated)
    proposed = len(entries)
    summary = LoopClosureSummary(
        proposed=proposed,
        validated=len(validated),
        refused=len(refused),
        pending=proposed - len(validated) - len(refused),
        approved_share=len(validated) / proposed if proposed else None,
        byzantine_proposed=len(byz),
        byzantine_validated=len(byz_validated),
        byzantine_validated_multi=sum(1 for e in byz_validated if multi(e)),
        latency_s=_latency(latencies),
    )
    return summary, dict(sorted(levels.items()))


def _chain_summary(data: RunData, node: int) -> ChainSummary:
    statuses = data.last_status
    heads = {s.head.hash for s in statuses.values()}
    roots = {s.state_root for s in statuses.values()}
    own = statuses.get(node)
    return ChainSummary(
        height=None if own is None else own.head.height,
        head=None if own is None else own.head.hash,
        heads_agree=len(heads) == 1 if statuses else None,
        state_roots_agree=len(roots) == 1 if statuses else None,
        nodes=len(statuses),
        heights={r: s.head.height for r, s in sorted(statuses.items())},
    )


def _wall_s(data: RunData, run: RunInfo) -> float | None:
    if data.finish is not None:
        wall = data.finish.get("wall_s")
        if isinstance(wall, int | float) and not isinstance(wall, bool) and wall > 0:
            return float(wall)
    if run.wall_start is not None and data.last_log_ns is not None:
        wall = data.last_log_ns / 1e9 - float(run.wall_start)
        return wall if wall > 0 else None
    return None


def evaluate(data: RunData, node: int | None = None) -> RunEvaluation:
    """Compute the run's summary from ``node``'s view (default: ``default_node``).

    Coverage counts the honest ground-truth keyframes with ``t`` up to the estimate's ``t`` and
    how many of them the estimate holds. Raises ``RunDataError`` naming the missing topic.
    """
    run = _require_run(data)
    byzantine = set(run.byzantine)
    node = default_node(data) if node is None else node
    est_topic = data.topic("estimate", node)
    status_topic = data.topic("status", node)
    if not data.ground_truth:
        raise RunDataError(f"{data.path}: no ground-truth keyframes ({data.topic('groundtruth')})")
    estimate_msg = data.estimates.get(node)
    if estimate_msg is None:
        raise RunDataError(f"{data.path}: no estimate from node {node} ({est_topic})")
    status = data.full_status.get(node)
    if status is None:
        raise RunDataError(f"{data.path}: no full status from node {node} ({status_topic})")
    estimate = estimate_poses(estimate_msg)
    try:
        result = ape(estimate, data.ground_truth)
    except ValueError as exc:
        raise RunDataError(f"{est_topic}: cannot align with the ground truth: {exc}") from None
    honest_est = {r: p for r, p in estimate.items() if r not in byzantine}
    honest_gt = {r: p for r, p in data.ground_truth.items() if r not in byzantine}
    try:
        result_honest: ApeResult | None = ape(honest_est, honest_gt)
    except ValueError:
        result_honest = None

    est_t = estimate_msg.t
    horizon = float(est_t) + 1e-6
    honest_kfs = [
        (r, kf)
        for r, kfs in honest_gt.items()
        for kf in kfs
        if data.gt_stamps.get(r, {}).get(kf, 0.0) <= horizon
    ]
    in_map = sum(1 for r, kf in honest_kfs if kf in estimate.get(r, {}))
    lc_summary, levels = _loop_closure_summary(data, status, byzantine)
    dropped: Counter[str] = Counter()
    for s in data.last_status.values():
        for reason, count in s.counters.items():
            dropped[reason] += count
    duration_s = None if run.duration_s is None else float(run.duration_s)
    wall_s = _wall_s(data, run)
    faults = data.fault_report if data.fault_report is not None else _faults(data, run, byzantine)
    summary = RunSummary(
        swarm=data.swarm,
        mode=run.mode,
        robots=run.robots,
        byzantine=tuple(sorted(byzantine)),
        attack=run.attack,
        duration_s=duration_s,
        seed=run.seed,
        node=node,
        estimate_t=est_t,
        estimate_mode=estimate_msg.mode,
        ape=_ape_summary(result.stats),
        ape_honest=_ape_summary(None if result_honest is None else result_honest.stats),
        per_robot={r: _ape_summary(s) for r, s in sorted(result.per_robot.items())},
        coverage=Coverage(
            honest_keyframes_in_map=in_map / len(honest_kfs) if honest_kfs else None,
            honest_keyframes=len(honest_kfs),
            in_map=in_map,
        ),
        excluded_robots=tuple(sorted(set(estimate_msg.excluded))),
        loop_closures=lc_summary,
        security_levels=levels,
        reputation=dict(sorted(status.reputation.items())),
        balances=dict(sorted(status.balances.items())),
        chain=_chain_summary(data, node),
        wall_s=wall_s,
        realtime_factor=duration_s / wall_s if duration_s and wall_s else None,
        dropped=dict(sorted(dropped.items())),
        dropped_total=sum(dropped.values()),
        out_of_range_deliveries=dropped["dropped:out_of_range"],
        out_of_range_in_flight=dropped["out_of_range_in_flight"],
        recording=RecordingSummary(
            file=str(data.path), messages=data.messages, skipped=dict(sorted(data.skipped.items()))
        ),
        faults=faults,
        deadreckoning=dead_reckoning_summary(data, byzantine),
        estimate_converged=estimate_msg.converged,
    )
    return RunEvaluation(
        node=node,
        summary=summary,
        ape=result,
        ape_honest=result_honest,
        estimate=estimate,
        loop_closures=_estimate_loop_closures(data, estimate_msg),
    )


def _faults(data: RunData, run: RunInfo, byzantine: set[int]) -> dict[str, Any] | None:
    """The ``faults`` section of a recorded run whose metadata lists its faults."""
    meta = run.faults
    if meta is None:
        return None
    schedule, injected = meta.get("schedule"), meta.get("injected")
    robots = run.robots
    if robots is None:
        robots = max(data.robots_seen, default=-1) + 1
    timeline = replace(
        data.timeline,
        injected=[dict(e) for e in injected if isinstance(e, Mapping)]
        if isinstance(injected, list)
        else [],
    )
    honest = set(range(robots)) - byzantine
    return timeline.report(honest, list(schedule) if isinstance(schedule, list) else [])


# -- outputs ---------------------------------------------------------------------------------


def build_pose_graph(data: RunData, count_skipped: bool = True) -> PoseGraph:
    """The odometry pose graph of every robot's recorded ``KeyframeMsg``s (bad ones skipped,
    and counted in ``data.skipped`` unless ``count_skipped`` is false)."""
    graph = PoseGraph()
    for robot, kfs in sorted(data.keyframes.items()):
        graph.add_robot(robot)
        for kf, msg in sorted(kfs.items()):
            try:
                graph.add_keyframe(robot, kf, msg.odometry, msg.covariance)
            except ValueError:
                if count_skipped:
                    data.skipped["invalid:keyframe"] += 1
    return graph


def dead_reckoning_summary(data: RunData, byzantine: set[int]) -> DeadReckoningSummary:
    """What dead reckoning would give over the same run: every honest robot's recorded odometry
    composed from its true keyframe-0 pose (``T(kf) = P0 * odom(kf)``, no loop closure),
    scored like a map (one joint SE(2) alignment)."""
    graph = build_pose_graph(data, count_skipped=False)
    estimate: dict[int, dict[int, Pose2]] = {}
    for robot in graph.robots():
        origin = data.ground_truth.get(robot, {}).get(0)
        if robot in byzantine or origin is None:
            continue
        estimate[robot] = {
            kf: se2_compose(origin, pose) for kf, pose in graph.dead_reckoning(robot).items()
        }
    honest_gt = {r: p for r, p in data.ground_truth.items() if r not in byzantine}
    try:
        rmse: float | None = ape(estimate, honest_gt).stats.rmse
    except ValueError:
        rmse = None
    return DeadReckoningSummary(rmse=rmse, keyframes=sum(len(p) for p in estimate.values()))


def _stamp(data: RunData, robot: int, kf: int) -> float | None:
    stamp = data.gt_stamps.get(robot, {}).get(kf)
    if stamp is None and kf in data.keyframes.get(robot, {}):
        stamp = data.keyframes[robot][kf].t
    return stamp


def write_outputs(data: RunData, evaluation: RunEvaluation, out_dir: str | Path) -> list[Path]:
    """Write ``summary.json``, ``tum/robot_<id>_{gt,est}.txt``, ``graph.g2o``,
    ``trajectories.png`` and ``ape_box.png`` under ``out_dir``; return the paths.

    The TUM estimates are the node's map after the joint alignment (in the ground-truth frame),
    stamped with the keyframe times, so ``evo_ape tum gt est`` without ``-a`` reproduces the
    joint APE; per-file alignment would hide inter-robot errors.
    """
    from bftslam.evaluation.plots import plot_ape_boxplot, plot_trajectories_ape

    out = Path(out_dir)
    tum = out / "tum"
    tum.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    aligned = align_poses(
        evaluation.estimate,
        evaluation.ape.rotation,
        evaluation.ape.translation,
        evaluation.ape.scale,
    )
    for robot in sorted(set(data.ground_truth) | set(aligned)):
        for suffix, poses in (("gt", data.ground_truth.get(robot)), ("est", aligned.get(robot))):
            if not poses:
                continue
            rows = [
                (s, poses[kf]) for kf in sorted(poses) if (s := _stamp(data, robot, kf)) is not None
            ]
            path = tum / f"robot_{robot}_{suffix}.txt"
            write_tum(path, [s for s, _ in rows], [p for _, p in rows])
            written.append(path)
    graph_path = out / "graph.g2o"
    write_g2o(graph_path, build_pose_graph(data), evaluation.loop_closures, evaluation.estimate)
    written.append(graph_path)
    title = f"node {evaluation.node} ({evaluation.summary.mode})"
    written.append(
        plot_trajectories_ape(
            out / "trajectories.png",
            evaluation.ape,
            data.ground_truth,
            title,
            byzantine=evaluation.summary.byzantine,
        )
    )
    written.append(plot_ape_boxplot(out / "ape_box.png", evaluation.ape, f"APE per robot, {title}"))
    summary_path = out / "summary.json"
    write_json(summary_path, evaluation.summary.to_json())
    written.append(summary_path)
    return written


def _fmt(value: float | None, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def headline(summary: RunSummary) -> str:
    """One line: the map's honest RMSE over its coverage next to dead reckoning's, approved
    share, Byzantine closures validated."""
    lc = summary.loop_closures
    cov = summary.coverage
    attack = summary.attack or "no attack"
    dead = summary.deadreckoning.rmse if summary.deadreckoning else None
    return (
        f"node {summary.node} ({summary.mode} mode, {attack}): "
        f"honest APE RMSE {_fmt(summary.ape_honest.rmse, '.3f', ' m')} "
        f"over {_fmt(cov.honest_keyframes_in_map, '.1%')} of the honest keyframes "
        f"({cov.in_map}/{cov.honest_keyframes}); "
        f"dead reckoning would give {_fmt(dead, '.3f', ' m')} over all of them; "
        f"approved {lc.validated}/{lc.proposed} ({_fmt(lc.approved_share, '.1%')}); "
        f"Byzantine validated {lc.byzantine_validated}/{lc.byzantine_proposed}"
    )


def evaluate_run(path: str | Path, out_dir: str | Path, node: int | None = None) -> RunEvaluation:
    """``load_run`` + ``evaluate`` + ``write_outputs``."""
    data = load_run(path)
    evaluation = evaluate(data, node)
    write_outputs(data, evaluation, out_dir)
    return evaluation
