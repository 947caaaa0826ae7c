"""``GET /api/reputation``: reputation and balances in one node's contract state."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, status

from dashboard.deps import ReadModelDep, reference_node
from dashboard.schemas import Reputation, ReputationEntry

router = APIRouter(prefix="/api", tags=["reputation"])


@router.get("/reputation", response_model=Reputation)
def get_reputation(
    model: ReadModelDep,
    node: Annotated[
        int | None, Query(ge=0, description="whose view (default: highest head)")
    ] = None,
) -> Reputation:
    """Every robot's reputation and balance as ``node`` sees them."""
    snapshot = reference_node(model, node)
    st = snapshot.status
    if st is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, detail=f"node {snapshot.robot} has published no status"
        )
    byz = model.byzantine()
    robots = sorted(set(st.reputation) | set(st.balances))
    return Reputation(
        node=snapshot.robot,
        t=st.t,
        entries=[
            ReputationEntry(
                robot=r,
                reputation=st.reputation.get(r, 0),
                balance=st.balances.get(r, 0),
                byzantine=r in byz,
            )
            for r in robots
        ],
    )
