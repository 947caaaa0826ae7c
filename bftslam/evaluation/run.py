"""Evaluate one recorded run (an MCAP file of ``bftslam record``) from one node's point of view.

Inputs read from the recording (``runfiles.recording.read_run``), ``<p>`` = ``bftslam/<swarm>``:

- ``<p>/run``: run metadata (``mode``, ``robots``, ``byzantine``, ``attack``, ``duration_s``,
  ``seed``, ``wall_start``); the last one wins.
- ``<p>/control``: the ``finish`` command carries the run's elapsed wall time ``wall_s``.
- ``<p>/groundtruth``: ``GroundTruth`` messages with a keyframe give the true keyframe poses.
- ``<p>/robot/<id>/sensor``: ``KeyframeMsg`` (odometry, for the g2o export) and
  ``LoopClosureMeasurement`` (measurement time ``t``, for the validation latency).
- ``<p>/robot/<node>/estimate``: the node's last optimised map.
- ``<p>/robot/<id>/status``: the evaluated node's last status with ``"full": true`` (loop
  closures, reputation, balances) and every node's last status (chain agreement, counters).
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

import math
import re
import statistics
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError

from bftslam.evaluation.faults import FaultTimeline
from contracts.se2 import Pose2, wrap_angle
from node import messages
from node.errors import DecodeError
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from runfiles.ape import ApeResult, align_poses, ape
from runfiles.export import write_g2o, write_json, write_tum
from runfiles.recording import read_run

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
    run: dict[str, Any] | None = None
    finish: dict[str, Any] | None = None
    ground_truth: Trajectories = field(default_factory=dict)
    gt_stamps: dict[int, dict[int, float]] = field(default_factory=dict)
    keyframes: dict[int, dict[int, messages.KeyframeMsg]] = field(default_factory=dict)
    measurements: dict[LoopClosureKey, messages.LoopClosureMeasurement] = field(
        default_factory=dict
    )
    estimates: dict[int, dict[str, Any]] = field(default_factory=dict)
    last_status: dict[int, dict[str, Any]] = field(default_factory=dict)
    full_status: dict[int, dict[str, Any]] = field(default_factory=dict)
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
        data.swarm = swarm
        data.run = record
    elif name == "control" and robot is None:
        if record.get("command") == "finish":
            data.finish = record
    elif name == "groundtruth" and robot is None:
        _ingest_message(data, record, "groundtruth")
    elif name == "sensor" and robot is not None:
        _ingest_message(data, record, "sensor")
    elif name == "estimate" and robot is not None:
        data.estimates[robot] = record
    elif name == "status" and robot is not None:
        data.last_status[robot] = record
        if record.get("full") is True:
            data.full_status[robot] = record
        _ingest_fault_status(data.timeline, robot, record)
    elif name == "block" and robot is not None:
        _ingest_fault_block(data.timeline, record)


def _ingest_fault_status(timeline: FaultTimeline, robot: int, status: Mapping[str, Any]) -> None:
    """A status's head (and validated loop closures, when full) for the faults section."""
    t, head = status.get("t"), status.get("head")
    if not isinstance(t, int | float) or isinstance(t, bool) or not isinstance(head, Mapping):
        return
    counters = status.get("counters")
    counters = counters if isinstance(counters, Mapping) else {}
    reorgs, depth = counters.get("reorgs", 0), counters.get("reorg_depth_max", 0)
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in (reorgs, depth)):
        return
    hash_, height, root = head.get("hash"), head.get("height"), status.get("state_root")
    if isinstance(hash_, str) and isinstance(height, int) and isinstance(root, str):
        timeline.head(float(t), robot, hash_, height, root, reorgs, depth)
    entries = status.get("loop_closures")
    if status.get("full") is True and isinstance(entries, list):
        keys = [
            key
            for e in entries
            if isinstance(e, Mapping)
            and e.get("status") == "validated"
            and (key := _lc_key(e)) is not None
        ]
        timeline.validated(float(t), robot, keys, reorgs)


def _lc_key(entry: Mapping[str, Any]) -> LoopClosureKey | None:
    """``(scene, sender, sender_keyframe, receiver, receiver_keyframe)`` of a status entry."""
    scene = entry.get("scene")
    ids: list[int] = []
    for k in ("sender", "sender_keyframe", "receiver", "receiver_keyframe"):
        v = entry.get(k)
        if not isinstance(v, int) or isinstance(v, bool):
            return None
        ids.append(v)
    if not isinstance(scene, str):
        return None
    return (scene, ids[0], ids[1], ids[2], ids[3])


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


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RunDataError(f"{what}: expected a finite number, got {value!r:.40}")
    return float(value)


def parse_estimate_poses(estimate: Mapping[str, Any], topic: str) -> Trajectories:
    """``estimate["poses"]`` (``{"<robot>": [[kf, x, y, theta], ...]}``) as trajectories."""
    raw = estimate.get("poses")
    if not isinstance(raw, Mapping):
        raise RunDataError(f"{topic}: estimate has no poses object")
    out: Trajectories = {}
    for robot_text, rows in raw.items():
        if not str(robot_text).isdigit() or not isinstance(rows, list):
            raise RunDataError(f"{topic}: bad poses entry for robot {robot_text!r:.20}")
        poses: dict[int, Pose2] = {}
        for row in rows:
            if not isinstance(row, list) or len(row) != 4 or isinstance(row[0], bool):
                raise RunDataError(f"{topic}: a pose must be [kf, x, y, theta]")
            if not isinstance(row[0], int) or row[0] < 0:
                raise RunDataError(f"{topic}: keyframe must be an integer >= 0")
            x, y, theta = (_number(v, topic) for v in row[1:])
            poses[row[0]] = (x, y, wrap_angle(theta))
        out[int(robot_text)] = poses
    return out


def _ids(value: Any) -> list[int]:
    if not isinstance(value, list):
        return []
    return sorted({int(v) for v in value if isinstance(v, int) and not isinstance(v, bool)})


def _int_map(value: Any) -> dict[str, int | float]:
    if not isinstance(value, Mapping):
        return {}
    out: dict[str, int | float] = {}
    for k, v in value.items():
        if isinstance(v, int | float) and not isinstance(v, bool):
            out[str(k)] = v
    return dict(sorted(out.items(), key=lambda kv: (len(kv[0]), kv[0])))


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "mean": None, "max": None}
    return {
        "median": statistics.median(values),
        "mean": statistics.fmean(values),
        "max": max(values),
    }


def _ape_dict(result: ApeResult | None) -> dict[str, float | int | None]:
    if result is None:
        return {k: None for k in ("rmse", "mean", "median", "std", "min", "max")} | {"count": 0}
    return dict(result.stats.as_dict())


# -- evaluation ------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunEvaluation:
    """The result of ``evaluate``: ``summary`` (the JSON of ``summary.json``), the joint APE
    ``ape`` over every robot of the node's map (``ape_honest`` over honest robots, ``None`` when
    fewer than 2 honest keyframes match), the node's raw ``estimate`` poses and the loop closures
    its map used (``loop_closures``, for g2o)."""

    node: int
    summary: dict[str, Any]
    ape: ApeResult
    ape_honest: ApeResult | None
    estimate: Trajectories
    loop_closures: tuple[LoopClosureEdge, ...]


def default_node(data: RunData) -> int:
    """The lowest-id honest robot of the recording."""
    run = _require_run(data)
    byzantine = set(_ids(run.get("byzantine")))
    honest = sorted((data.robots_seen | set(data.ground_truth)) - byzantine)
    if not honest:
        raise RunDataError(f"{data.path}: no honest robot in the recording")
    return honest[0]


def _require_run(data: RunData) -> dict[str, Any]:
    if data.run is None:
        raise RunDataError(f"{data.path}: no run metadata ({data.topic('run')})")
    return data.run


def _estimate_loop_closures(
    data: RunData, estimate: Mapping[str, Any], topic: str
) -> tuple[LoopClosureEdge, ...]:
    """Edges of ``estimate["loop_closures"]``, with the measured covariance when recorded."""
    covariances = {
        (m.sender, m.sender_keyframe, m.receiver, m.receiver_keyframe): m.covariance
        for m in data.measurements.values()
    }
    edges: list[LoopClosureEdge] = []
    for row in estimate.get("loop_closures") or []:
        if not isinstance(row, list) or len(row) != 7:
            raise RunDataError(f"{topic}: a loop closure must be [s, skf, r, rkf, dx, dy, dth]")
        s, skf, r, rkf = (int(_number(v, topic)) for v in row[:4])
        dx, dy, dth = (_number(v, topic) for v in row[4:])
        edges.append(
            LoopClosureEdge(s, skf, r, rkf, (dx, dy, dth), covariances.get((s, skf, r, rkf)))
        )
    return tuple(edges)


def _loop_closure_summary(
    data: RunData, status: Mapping[str, Any], byzantine: set[int]
) -> tuple[dict[str, Any], dict[str, int]]:
    entries = [e for e in status.get("loop_closures") or [] if isinstance(e, Mapping)]
    validated = [e for e in entries if e.get("status") == "validated"]
    refused = [e for e in entries if e.get("status") == "refused"]
    byz = [e for e in entries if e.get("sender") in byzantine]
    byz_validated = [e for e in validated if e.get("sender") in byzantine]

    def multi(entry: Mapping[str, Any]) -> bool:
        sets = entry.get("robot_sets") or []
        return bool(sets) and all(
            isinstance(s, list) and len(set(s) & byzantine) >= 2 for s in sets
        )

    latencies: list[float] = []
    for e in validated:
        validated_t = e.get("validated_t")
        key: LoopClosureKey = (
            e.get("scene"),
            e.get("sender"),
            e.get("sender_keyframe"),
            e.get("receiver"),
            e.get("receiver_keyframe"),
        )  # type: ignore[assignment]
        measurement = data.measurements.get(key)
        if measurement is not None and isinstance(validated_t, int | float):
            latencies.append(float(validated_t) - measurement.t)
    levels: Counter[int] = Counter()
    for e in validated:
        level = e.get("security_level")
        if isinstance(level, int) and not isinstance(level, bool):
            levels[level] += 1
    proposed = len(entries)
    summary = {
        "proposed": proposed,
        "validated": len(validated),
        "refused": len(refused),
        "pending": proposed - len(validated) - len(refused),
        "approved_share": len(validated) / proposed if proposed else None,
        "byzantine_proposed": len(byz),
        "byzantine_validated": len(byz_validated),
        "byzantine_validated_multi": sum(1 for e in byz_validated if multi(e)),
        "latency_s": {**_stats(latencies), "count": len(latencies)},
    }
    return summary, {str(k): v for k, v in sorted(levels.items())}


def _chain_summary(data: RunData, node: int) -> dict[str, Any]:
    statuses = data.last_status
    heads = {r: (s.get("head") or {}).get("hash") for r, s in statuses.items()}
    roots = {r: s.get("state_root") for r, s in statuses.items()}
    own_head = (statuses.get(node) or {}).get("head") or {}
    return {
        "height": own_head.get("height"),
        "head": own_head.get("hash"),
        "heads_agree": len(set(heads.values())) == 1 if heads else None,
        "state_roots_agree": len(set(roots.values())) == 1 if roots else None,
        "nodes": len(statuses),
        "heights": {
            str(r): (s.get("head") or {}).get("height") for r, s in sorted(statuses.items())
        },
    }


def _wall_s(data: RunData, run: Mapping[str, Any]) -> float | None:
    if data.finish is not None:
        wall = data.finish.get("wall_s")
        if isinstance(wall, int | float) and not isinstance(wall, bool) and wall > 0:
            return float(wall)
    start = run.get("wall_start")
    if isinstance(start, int | float) and data.last_log_ns is not None:
        wall = data.last_log_ns / 1e9 - float(start)
        return wall if wall > 0 else None
    return None


def evaluate(data: RunData, node: int | None = None) -> RunEvaluation:
    """Compute the run's summary from ``node``'s view (default: ``default_node``).

    Coverage counts the honest ground-truth keyframes with ``t`` up to the estimate's ``t`` and
    how many of them the estimate holds. Raises ``RunDataError`` naming the missing topic.
    """
    run = _require_run(data)
    byzantine = set(_ids(run.get("byzantine")))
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
    estimate = parse_estimate_poses(estimate_msg, est_topic)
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

    est_t = estimate_msg.get("t")
    horizon = float(est_t) + 1e-6 if isinstance(est_t, int | float) else math.inf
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
        for reason, count in _int_map(s.get("counters")).items():
            dropped[reason] += int(count)
    duration = run.get("duration_s")
    duration_s = float(duration) if isinstance(duration, int | float) else None
    wall_s = _wall_s(data, run)
    faults = data.fault_report if data.fault_report is not None else _faults(data, run, byzantine)
    summary: dict[str, Any] = {
        "swarm": data.swarm,
        "mode": run.get("mode"),
        "robots": run.get("robots"),
        "byzantine": sorted(byzantine),
        "attack": run.get("attack"),
        "duration_s": duration_s,
        "seed": run.get("seed"),
        "node": node,
        "estimate_t": est_t,
        "estimate_mode": estimate_msg.get("mode"),
        "ape": _ape_dict(result),
        "ape_honest": _ape_dict(result_honest),
        "per_robot": {str(r): s.as_dict() for r, s in sorted(result.per_robot.items())},
        "coverage": {
            "honest_keyframes_in_map": in_map / len(honest_kfs) if honest_kfs else None,
            "honest_keyframes": len(honest_kfs),
            "in_map": in_map,
        },
        "excluded_robots": _ids(estimate_msg.get("excluded")),
        "loop_closures": lc_summary,
        "security_levels": levels,
        "reputation": _int_map(status.get("reputation")),
        "balances": _int_map(status.get("balances")),
        "chain": _chain_summary(data, node),
        "wall_s": wall_s,
        "realtime_factor": duration_s / wall_s if duration_s and wall_s else None,
        "dropped": dict(sorted(dropped.items())),
        "dropped_total": sum(dropped.values()),
        "recording": {
            "file": str(data.path),
            "messages": data.messages,
            "skipped": dict(sorted(data.skipped.items())),
        },
    }
    if faults is not None:
        summary["faults"] = faults
    return RunEvaluation(
        node=node,
        summary=summary,
        ape=result,
        ape_honest=result_honest,
        estimate=estimate,
        loop_closures=_estimate_loop_closures(data, estimate_msg, est_topic),
    )


def _faults(data: RunData, run: Mapping[str, Any], byzantine: set[int]) -> dict[str, Any] | None:
    """The ``faults`` section of a recorded run whose metadata lists its faults."""
    meta = run.get("faults")
    if not isinstance(meta, Mapping):
        return None
    schedule, injected = meta.get("schedule"), meta.get("injected")
    robots = run.get("robots")
    if not isinstance(robots, int) or isinstance(robots, bool):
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


def build_pose_graph(data: RunData) -> PoseGraph:
    """The odometry pose graph of every robot's recorded ``KeyframeMsg``s (bad ones skipped)."""
    graph = PoseGraph()
    for robot, kfs in sorted(data.keyframes.items()):
        graph.add_robot(robot)
        for kf, msg in sorted(kfs.items()):
            try:
                graph.add_keyframe(robot, kf, msg.odometry, msg.covariance)
            except ValueError:
                data.skipped["invalid:keyframe"] += 1
    return graph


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
    title = f"node {evaluation.node} ({evaluation.summary.get('mode')})"
    written.append(
        plot_trajectories_ape(
            out / "trajectories.png",
            evaluation.ape,
            data.ground_truth,
            title,
            byzantine=evaluation.summary.get("byzantine", ()),
        )
    )
    written.append(plot_ape_boxplot(out / "ape_box.png", evaluation.ape, f"APE per robot, {title}"))
    summary_path = out / "summary.json"
    write_json(summary_path, evaluation.summary)
    written.append(summary_path)
    return written


def _fmt(value: float | None, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def headline(summary: Mapping[str, Any]) -> str:
    """One line: RMSE, coverage, approved share, Byzantine closures validated."""
    lc = summary["loop_closures"]
    cov = summary["coverage"]
    attack = summary.get("attack") or "no attack"
    return (
        f"node {summary['node']} ({summary.get('mode')}, {attack}): "
        f"APE RMSE {_fmt(summary['ape']['rmse'], '.3f', ' m')} "
        f"(honest {_fmt(summary['ape_honest']['rmse'], '.3f', ' m')}); "
        f"coverage {_fmt(cov['honest_keyframes_in_map'], '.1%')} "
        f"({cov['in_map']}/{cov['honest_keyframes']}); "
        f"approved {lc['validated']}/{lc['proposed']} ({_fmt(lc['approved_share'], '.1%')}); "
        f"Byzantine validated {lc['byzantine_validated']}/{lc['byzantine_proposed']}"
    )


def evaluate_run(path: str | Path, out_dir: str | Path, node: int | None = None) -> RunEvaluation:
    """``load_run`` + ``evaluate`` + ``write_outputs``."""
    data = load_run(path)
    evaluation = evaluate(data, node)
    write_outputs(data, evaluation, out_dir)
    return evaluation
