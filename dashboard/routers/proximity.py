"""``GET /api/proximity``: the latest proximity graph."""

from __future__ import annotations

from fastapi import APIRouter

from dashboard.deps import ReadModelDep
from dashboard.schemas import Proximity

router = APIRouter(prefix="/api", tags=["proximity"])


@router.get("/proximity", response_model=Proximity)
def get_proximity(model: ReadModelDep) -> Proximity:
    """Radio links of the latest ``ProximityGraph`` (empty before the first)."""
    graph = model.proximity()
    if graph is None:
        return Proximity(t=None, edges=[])
    return Proximity(t=graph.t, edges=[[a, b] for a, b in graph.edges])
