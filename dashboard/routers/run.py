"""``GET /api/run``: the run metadata (Byzantine robots, attack, mode, ...)."""

from __future__ import annotations

from fastapi import APIRouter

from dashboard.deps import ReadModelDep
from dashboard.schemas import RunInfo

router = APIRouter(prefix="/api", tags=["run"])


@router.get("/run", response_model=RunInfo)
def get_run(model: ReadModelDep) -> RunInfo:
    """The launcher's run metadata; ``known`` is false before it is published."""
    meta = model.run()
    return RunInfo(
        known=meta is not None,
        byzantine=sorted(model.byzantine()),
        metadata={} if meta is None else meta.to_json(),
    )
