"""``GET /api/map``: one node's optimised map against ground truth, with its APE."""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import APIRouter, Query

from bftslam.evaluation.ape import ApeResult, align_poses, ape
from dashboard.deps import ReadModelDep, reference_node
from dashboard.schemas import ApeSummary, MapView, RobotPosition, Trajectory

router = APIRouter(prefix="/api", tags=["map"])

Trajs = dict[int, dict[int, tuple[float, float, float]]]


def _trajectories(trajs: Trajs) -> list[Trajectory]:
    return [
        Trajectory(robot=r, poses=[[kf, *pose] for kf, pose in sorted(kfs.items())])
        for r, kfs in sorted(trajs.items())
    ]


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


@router.get("/map", response_model=MapView)
def get_map(
    model: ReadModelDep,
    node: Annotated[
        int | None, Query(ge=0, description="whose map (default: highest head)")
    ] = None,
) -> MapView:
    """``node``'s latest estimate; aligned to ground truth (one joint Umeyama) when the ground
    truth of at least two of its keyframes is known, else in the node's own frame."""
    snapshot = reference_node(model, node)
    estimate = snapshot.estimate
    est: Trajs = {}
    if estimate is not None:
        est = {r: {kf: (x, y, th) for kf, x, y, th in rows} for r, rows in estimate.poses.items()}
    gt = model.ground_truth_keyframes()
    result = _ape(est, gt) if est and gt else None
    shown = est
    if result is not None:
        shown = align_poses(est, result.rotation, result.translation, result.scale)
    summary = None
    if result is not None:
        summary = ApeSummary(
            rmse=result.stats.rmse,
            mean=result.stats.mean,
            max=result.stats.max,
            matched=result.matched,
            per_robot_rmse={r: s.rmse for r, s in result.per_robot.items()},
            unmatched_robots=list(result.unmatched_robots),
        )
    return MapView(
        node=snapshot.robot,
        t=estimate.t if estimate is not None else None,
        mode=estimate.mode if estimate is not None else None,
        included=list(estimate.included) if estimate is not None else [],
        excluded=list(estimate.excluded) if estimate is not None else [],
        aligned=result is not None,
        estimate=_trajectories(shown),
        ground_truth=_trajectories(gt),
        positions=[
            RobotPosition(robot=r, t=p.t, x=p.x, y=p.y, theta=p.theta)
            for r, p in sorted(model.positions().items())
        ],
        loop_closures=[list(lc) for lc in estimate.loop_closures] if estimate is not None else [],
        ape=summary,
        byzantine=sorted(model.byzantine()),
    )
