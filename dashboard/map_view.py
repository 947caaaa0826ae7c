"""Build ``GET /api/map``'s ``MapView``: one node's optimised map against ground truth.

``build_map(model, snapshot, max_points)``:

- the node's latest estimate, aligned to ground truth (one joint Umeyama,
  ``runfiles.ape``) when the ground truth of at least two of its keyframes is known,
  else in the node's own frame; the APE of that alignment;
- every trajectory (estimate and ground truth) thinned by ``thin`` to ``max_points`` poses (the
  APE and the loop-closure end points use every pose); map coordinates are rounded to
  ``MAP_DECIMALS`` decimals (0.1 mm, 0.1 mrad: far below what a page can show, and a map of
  a long run stays a few hundred kB);
- the loop closures of the node's latest full status drawn between the shown (aligned) positions
  of their two keyframes, with the contract status and whether the node's optimisation used them;
  a keyframe the estimate lacks (e.g. of a robot the secured map leaves out, as it does a
  Byzantine one) stands at its true pose when the map is aligned to ground truth;
- scenes at the mean position of the keyframes seen to observe them (ground truth when the map
  is aligned, else the estimate).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypeVar

from dashboard.read_model import NodeSnapshot, ReadModel
from dashboard.schemas import (
    ApeSummary,
    EndSource,
    MapLoopClosure,
    MapScene,
    MapView,
    RobotPosition,
    Trajectory,
)
from runfiles.ape import ApeResult, align_poses, ape

Pose = tuple[float, float, float]
Trajs = dict[int, dict[int, Pose]]
"""``robot -> keyframe -> (x, y, theta)``."""

DEFAULT_MAX_POINTS = 300
"""Poses per trajectory by default."""
MAX_MAX_POINTS = 5000
MAX_MAP_LOOP_CLOSURES = 1000
MAP_DECIMALS = 4

_T = TypeVar("_T")


def thin(rows: Sequence[_T], max_points: int) -> list[_T]:
    """At most ``max_points`` (>= 2) of ``rows``, evenly spaced by index, first and last kept."""
    n = len(rows)
    if n <= max_points:
        return list(rows)
    step = (n - 1) / (max_points - 1)
    return [rows[round(i * step)] for i in range(max_points)]


def _rounded(values: Sequence[float]) -> list[float]:
    return [round(v, MAP_DECIMALS) for v in values]


def _trajectories(trajs: Trajs, max_points: int) -> list[Trajectory]:
    out = []
    for robot, kfs in sorted(trajs.items()):
        rows = [[kf, *_rounded(pose)] for kf, pose in sorted(kfs.items())]
        out.append(Trajectory(robot=robot, poses=thin(rows, max_points), total_poses=len(rows)))
    return out


def _ape(est: Trajs, gt: Trajs) -> ApeResult | None:
    """Joint-alignment APE, ``None`` when it cannot be computed or is not finite."""
    try:
        result = ape(est, gt)
    except (ValueError, ArithmeticError, IndexError):
        return None
    values = [result.stats.rmse, result.stats.mean, result.stats.max, result.scale]
    values += [float(x) for x in result.rotation.reshape(-1)]
    values += [float(x) for x in result.translation.reshape(-1)]
    values += [s.rmse for s in result.per_robot.values()]
    return result if all(math.isfinite(v) for v in values) else None


def _end(shown: Trajs, gt: Trajs | None, robot: int, kf: int) -> tuple[Pose, EndSource] | None:
    pose = shown.get(robot, {}).get(kf)
    if pose is not None:
        return pose, "estimate"
    pose = gt.get(robot, {}).get(kf) if gt is not None else None
    return (pose, "ground_truth") if pose is not None else None


def _loop_closure_edges(
    snapshot: NodeSnapshot, shown: Trajs, gt: Trajs | None
) -> tuple[list[MapLoopClosure], int]:
    """``gt``: ground truth in the shown frame (``None`` when the map is not aligned)."""
    full = snapshot.full_status
    records = (full.loop_closures or ()) if full is not None else ()
    estimate = snapshot.estimate
    used: set[tuple[int, ...]] = set()
    if estimate is not None:
        used = {tuple(int(v) for v in lc[:4]) for lc in estimate.loop_closures if len(lc) >= 4}
    edges: list[MapLoopClosure] = []
    for r in reversed(records):  # newest first, then restored to index order
        if len(edges) >= MAX_MAP_LOOP_CLOSURES:
            break
        a = _end(shown, gt, r.sender, r.sender_keyframe)
        b = _end(shown, gt, r.receiver, r.receiver_keyframe)
        if a is None or b is None:
            continue
        edges.append(
            MapLoopClosure(
                index=r.index,
                status=r.status,
                security_level=r.security_level,
                sender=r.sender,
                receiver=r.receiver,
                used=(r.sender, r.sender_keyframe, r.receiver, r.receiver_keyframe) in used,
                sender_xy=_rounded(a[0][:2]),
                receiver_xy=_rounded(b[0][:2]),
                sender_end=a[1],
                receiver_end=b[1],
            )
        )
    edges.reverse()
    return edges, len(records)


def _scenes(model: ReadModel, where: Trajs) -> list[MapScene]:
    out = []
    for name, seen in model.scenes().items():
        points = [where[r][kf] for r, kf in seen if kf in where.get(r, {})]
        if not points:
            continue
        x = sum(p[0] for p in points) / len(points)
        y = sum(p[1] for p in points) / len(points)
        x, y = _rounded((x, y))
        out.append(MapScene(name=name, x=x, y=y, observations=len(seen)))
    return out


def build_map(model: ReadModel, snapshot: NodeSnapshot, max_points: int) -> MapView:
    """``snapshot``'s map as the module docstring describes it."""
    estimate = snapshot.estimate
    est: Trajs = {}
    if estimate is not None:
        est = {r: {kf: (x, y, th) for kf, x, y, th in rows} for r, rows in estimate.poses.items()}
    gt = model.ground_truth_keyframes()
    result = _ape(est, gt) if est and gt else None
    shown = est
    summary = None
    if result is not None:
        shown = align_poses(est, result.rotation, result.translation, result.scale)
        summary = ApeSummary(
            rmse=result.stats.rmse,
            mean=result.stats.mean,
            max=result.stats.max,
            matched=result.matched,
            per_robot_rmse={r: s.rmse for r, s in result.per_robot.items()},
            unmatched_robots=list(result.unmatched_robots),
        )
    edges, total = _loop_closure_edges(snapshot, shown, gt if result is not None else None)
    return MapView(
        node=snapshot.robot,
        t=estimate.t if estimate is not None else None,
        mode=estimate.mode if estimate is not None else None,
        included=list(estimate.included) if estimate is not None else [],
        excluded=list(estimate.excluded) if estimate is not None else [],
        aligned=result is not None,
        max_points=max_points,
        estimate=_trajectories(shown, max_points),
        ground_truth=_trajectories(gt, max_points),
        positions=[
            RobotPosition(robot=r, t=p.t, x=p.x, y=p.y, theta=p.theta)
            for r, p in sorted(model.positions().items())
        ],
        scenes=_scenes(model, gt if result is not None else shown),
        loop_closures=[list(lc) for lc in estimate.loop_closures] if estimate is not None else [],
        loop_closure_edges=edges,
        loop_closures_total=total,
        ape=summary,
        byzantine=sorted(model.byzantine()),
    )
