"""Standard file formats: TUM trajectories, g2o pose graphs, JSON and CSV tables.

- TUM (Sturm et al., IROS 2012; evo's ``file_interface``): one pose per line,
  ``timestamp tx ty tz qx qy qz qw``; an SE(2) pose is written with ``z = 0`` and the yaw
  quaternion ``(0, 0, sin(theta/2), cos(theta/2))``.
- g2o (Kuemmerle et al., "g2o: A general framework for graph optimization", ICRA 2011):
  ``VERTEX_SE2 id x y theta`` and ``EDGE_SE2 i j dx dy dtheta I11 I12 I13 I22 I23 I33`` with the
  upper triangle of the information matrix ``Sigma^-1``, as read by ``gtsam.readG2o``. Vertex id
  of ``(robot, keyframe)`` is ``robot * 1_000_000 + keyframe`` (``g2o_vertex_id``), so ids stay
  readable and fit a 32-bit int for robot ids below 2147.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from contracts.se2 import Matrix3, Pose2, wrap_angle
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from runfiles.ape import ApeResult

G2O_ROBOT_STRIDE = 1_000_000
DEFAULT_LOOP_CLOSURE_COVARIANCE: Matrix3 = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 1e-4)
"""Written for loop closures without a covariance: the optimiser's default 0.05 m / 0.01 rad."""


class HasPoses(Protocol):
    """Anything with ``poses: dict[robot, dict[kf, Pose2]]`` (``node.mapping.pgo.MapEstimate``)."""

    @property
    def poses(self) -> Mapping[int, Mapping[int, Pose2]]: ...


def yaw_to_quaternion(theta: float) -> tuple[float, float, float, float]:
    """``(qx, qy, qz, qw)`` of a rotation by ``theta`` about z."""
    return (0.0, 0.0, math.sin(theta / 2.0), math.cos(theta / 2.0))


def quaternion_to_yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw of a unit quaternion (ZYX Euler angles), wrapped to ``(-pi, pi]``."""
    return wrap_angle(math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))


def write_tum(path: str | Path, stamps: Sequence[float], poses: Sequence[Pose2]) -> None:
    """Write a TUM trajectory: ``len(stamps) == len(poses)``, stamps in seconds."""
    if len(stamps) != len(poses):
        raise ValueError(f"{len(stamps)} stamps for {len(poses)} poses")
    lines = []
    for stamp, (x, y, theta) in zip(stamps, poses, strict=True):
        qx, qy, qz, qw = yaw_to_quaternion(theta)
        lines.append(f"{stamp:.9f} {x:.9f} {y:.9f} 0 {qx:.9f} {qy:.9f} {qz:.12f} {qw:.12f}\n")
    Path(path).write_text("".join(lines), encoding="utf-8")


def read_tum(path: str | Path) -> tuple[list[float], list[Pose2]]:
    """Read a TUM trajectory as ``(stamps, (x, y, yaw) poses)``; ``#`` lines are comments."""
    stamps: list[float] = []
    poses: list[Pose2] = []
    for number, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = text.replace(",", " ").split()
        if len(fields) != 8:
            raise ValueError(f"{path}:{number}: expected 8 fields, got {len(fields)}")
        t, x, y, _z, qx, qy, qz, qw = (float(f) for f in fields)
        stamps.append(t)
        poses.append((x, y, quaternion_to_yaw(qx, qy, qz, qw)))
    return stamps, poses


def write_tum_trajectories(
    directory: str | Path,
    poses: Mapping[int, Mapping[int, Pose2]],
    stamps: Mapping[int, Mapping[int, float]] | None = None,
    prefix: str = "robot",
) -> list[Path]:
    """Write one ``{prefix}_{robot}.tum`` per robot; stamps default to the keyframe index."""
    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for robot, kfs in sorted(poses.items()):
        keys = sorted(kfs)
        robot_stamps = [float(kf) if stamps is None else stamps[robot][kf] for kf in keys]
        path = out_dir / f"{prefix}_{robot}.tum"
        write_tum(path, robot_stamps, [kfs[kf] for kf in keys])
        written.append(path)
    return written


def g2o_vertex_id(robot: int, keyframe: int) -> int:
    """g2o vertex id of ``(robot, keyframe)``: ``robot * 1_000_000 + keyframe``."""
    if not 0 <= keyframe < G2O_ROBOT_STRIDE or robot < 0:
        raise ValueError(f"cannot encode vertex ({robot}, {keyframe}) as a g2o id")
    return robot * G2O_ROBOT_STRIDE + keyframe


def information_upper(covariance: Matrix3) -> tuple[float, float, float, float, float, float]:
    """Upper triangle ``(I11, I12, I13, I22, I23, I33)`` of ``Sigma^-1``."""
    info = np.linalg.inv(np.asarray(covariance, dtype=float).reshape(3, 3))
    return (
        float(info[0, 0]),
        float(info[0, 1]),
        float(info[0, 2]),
        float(info[1, 1]),
        float(info[1, 2]),
        float(info[2, 2]),
    )


def _edge_line(i: int, j: int, t: Pose2, covariance: Matrix3) -> str:
    info = " ".join(f"{v:.9g}" for v in information_upper(covariance))
    return f"EDGE_SE2 {i} {j} {t[0]:.9f} {t[1]:.9f} {t[2]:.9f} {info}\n"


def write_g2o(
    path: str | Path,
    graph: PoseGraph,
    loop_closures: Iterable[LoopClosureEdge],
    estimate: Mapping[int, Mapping[int, Pose2]] | HasPoses | None = None,
) -> None:
    """Write the pose graph as g2o: vertices, odometry edges, then loop-closure edges.

    ``estimate`` is a ``MapEstimate`` (its ``poses``) or ``dict[robot, dict[kf, Pose2]]``;
    robots it lacks (or all, when ``None``) are written at their dead reckoning. Loop closures
    with an endpoint outside the written vertices are skipped; missing covariances are written
    as ``DEFAULT_LOOP_CLOSURE_COVARIANCE``.
    """
    poses: Mapping[int, Mapping[int, Pose2]] = {}
    if estimate is not None:
        poses = estimate if isinstance(estimate, Mapping) else estimate.poses
    lines: list[str] = []
    written: set[tuple[int, int]] = set()
    for robot in graph.robots():
        robot_poses = poses.get(robot) or graph.dead_reckoning(robot)
        for kf in range(graph.num_keyframes(robot)):
            if kf not in robot_poses:
                continue
            x, y, theta = robot_poses[kf]
            lines.append(f"VERTEX_SE2 {g2o_vertex_id(robot, kf)} {x:.9f} {y:.9f} {theta:.9f}\n")
            written.add((robot, kf))
    for robot in graph.robots():
        for edge in graph.odometry_edges(robot):
            if (robot, edge.keyframe - 1) in written and (robot, edge.keyframe) in written:
                lines.append(
                    _edge_line(
                        g2o_vertex_id(robot, edge.keyframe - 1),
                        g2o_vertex_id(robot, edge.keyframe),
                        edge.odometry,
                        edge.covariance,
                    )
                )
    for lc in loop_closures:
        if lc.tail in written and lc.head in written:
            lines.append(
                _edge_line(
                    g2o_vertex_id(*lc.tail),
                    g2o_vertex_id(*lc.head),
                    lc.transform,
                    lc.covariance or DEFAULT_LOOP_CLOSURE_COVARIANCE,
                )
            )
    Path(path).write_text("".join(lines), encoding="utf-8")


def read_g2o(
    path: str | Path,
) -> tuple[dict[int, Pose2], list[tuple[int, int, Pose2, tuple[float, ...]]]]:
    """Read ``VERTEX_SE2`` / ``EDGE_SE2`` lines: ``(vertices by id, [(i, j, T, info upper)])``."""
    vertices: dict[int, Pose2] = {}
    edges: list[tuple[int, int, Pose2, tuple[float, ...]]] = []
    for number, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if fields[0] == "VERTEX_SE2" and len(fields) == 5:
            vertices[int(fields[1])] = (float(fields[2]), float(fields[3]), float(fields[4]))
        elif fields[0] == "EDGE_SE2" and len(fields) == 12:
            t = (float(fields[3]), float(fields[4]), float(fields[5]))
            edges.append((int(fields[1]), int(fields[2]), t, tuple(float(f) for f in fields[6:])))
        else:
            raise ValueError(f"{path}:{number}: unsupported g2o line {fields[0]!r}")
    return vertices, edges


def to_jsonable(value: Any) -> Any:
    """Convert dataclasses, numpy arrays/scalars, tuples and int-keyed dicts to JSON values."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: str | Path, value: Any) -> None:
    """Write ``to_jsonable(value)`` as indented, key-sorted JSON (non-finite floats -> null)."""
    text = json.dumps(to_jsonable(value), indent=2, sort_keys=True, allow_nan=False)
    Path(path).write_text(text + "\n", encoding="utf-8")


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write dict rows as CSV; columns in first-seen order over all rows, blanks when absent."""
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    with Path(path).open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, restval="")
        writer.writeheader()
        for row in rows:
            writer.writerow(dict(row))


def read_csv(path: str | Path) -> list[dict[str, str]]:
    """Read a CSV written by ``write_csv`` as string-valued dict rows."""
    with Path(path).open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def ape_table_rows(result: ApeResult, label: str = "") -> list[dict[str, Any]]:
    """Rows ``{label, robot, rmse, mean, median, std, min, max, count}`` of an ``ApeResult``.

    One row per robot, then ``robot = "all"`` for the joint statistics.
    """
    rows: list[dict[str, Any]] = []
    for robot, stats in sorted(result.per_robot.items()):
        rows.append({"label": label, "robot": robot, **stats.as_dict()})
    rows.append({"label": label, "robot": "all", **result.stats.as_dict()})
    return rows
