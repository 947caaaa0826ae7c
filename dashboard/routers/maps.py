"""``GET /api/map``: one node's optimised map against ground truth, with its APE."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from dashboard.deps import ReadModelDep, reference_node
from dashboard.map_view import DEFAULT_MAX_POINTS, MAX_MAX_POINTS, build_map
from dashboard.schemas import MapView

router = APIRouter(prefix="/api", tags=["map"])


@router.get("/map", response_model=MapView)
def get_map(
    model: ReadModelDep,
    node: Annotated[
        int | None, Query(ge=0, description="whose map (default: highest head)")
    ] = None,
    max_points: Annotated[
        int, Query(ge=2, le=MAX_MAX_POINTS, description="most poses per trajectory")
    ] = DEFAULT_MAX_POINTS,
) -> MapView:
    """``node``'s latest estimate; aligned to ground truth (one joint Umeyama) when the ground
    truth of at least two of its keyframes is known, else in the node's own frame. Trajectories
    are thinned to ``max_points`` poses each; loop closures are drawn between the optimised
    positions of their keyframes; scenes sit where their keyframes are."""
    return build_map(model, reference_node(model, node), max_points)
