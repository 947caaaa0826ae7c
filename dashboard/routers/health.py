"""``GET /healthz``: liveness and ingestion counters."""

from __future__ import annotations

from fastapi import APIRouter

from dashboard.deps import ReadModelDep
from dashboard.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz(model: ReadModelDep) -> Health:
    """Always 200 while the process serves."""
    return Health(
        status="ok",
        swarm=model.swarm,
        messages=model.messages,
        nodes=len(model.node_ids()),
        sim_t=model.sim_t,
        dropped=model.drops(),
        chain_sync=model.sync_counts(),
    )
