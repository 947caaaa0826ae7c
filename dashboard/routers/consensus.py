"""``GET /api/consensus``: do the nodes agree on their chain head and state root? Forks seen."""

from __future__ import annotations

from fastapi import APIRouter

from dashboard.deps import ReadModelDep
from dashboard.schemas import Consensus, Fork, ForkBlock, NodeHead

router = APIRouter(prefix="/api", tags=["consensus"])

MAX_FORKS_SHOWN = 20


@router.get("/consensus", response_model=Consensus)
def get_consensus(model: ReadModelDep) -> Consensus:
    """Heads and state roots of every node's latest status (agreement is false without nodes),
    each node's reorg and equivocation counters, and the forks seen on gossip."""
    heads = [
        NodeHead(
            node=s.robot,
            t=s.status.t,
            height=s.status.head.height,
            hash=s.status.head.hash,
            total_difficulty=s.status.head.total_difficulty,
            state_root=s.status.state_root,
            reorgs=s.status.counters.get("reorgs", 0),
            reorg_depth_max=s.status.counters.get("reorg_depth_max", 0),
            equivocations=s.status.equivocations,
        )
        for s in model.nodes()
        if s.status is not None
    ]
    heights = [h.height for h in heads]
    forks_seen, forks = model.forks(MAX_FORKS_SHOWN)
    return Consensus(
        nodes=len(heads),
        heads_agree=bool(heads) and len({h.hash for h in heads}) == 1,
        state_roots_agree=bool(heads) and len({h.state_root for h in heads}) == 1,
        min_height=min(heights) if heights else None,
        max_height=max(heights) if heights else None,
        heads=heads,
        forks_seen=forks_seen,
        forks=[
            Fork(height=h, blocks=[ForkBlock(hash=b, signer=s) for b, s in blocks])
            for h, blocks in forks
        ],
    )
