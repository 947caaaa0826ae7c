"""``/api/nodes``: the nodes, their canonical chains' recent blocks, transactions and loop
closures (blocks: ``ReadModel.blocks``, from the node's ``chain`` queryable when fetched, else
from gossip)."""

from __future__ import annotations

import re
from collections import Counter
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, status

from dashboard.canonical import MAX_CHAIN_BLOCKS
from dashboard.deps import NodeDep, ReadModelDep
from dashboard.documents import BlockDoc, LoopClosureStatus
from dashboard.read_model import NodeSnapshot
from dashboard.schemas import BlockPage, LoopClosures, NodeSummary, TxLookup

router = APIRouter(prefix="/api/nodes", tags=["nodes"])

HASH = re.compile(r"^[0-9a-fA-F]{64}$")
MAX_HEIGHT_DIGITS = 12


def summary(s: NodeSnapshot, byzantine: frozenset[int]) -> NodeSummary:
    """The nodes-list entry of ``s``; ``byzantine``: ``ReadModel.byzantine()``."""
    st = s.status
    attack = st.attack if st is not None else None
    return NodeSummary(
        id=s.robot,
        head=st.head if st is not None else None,
        state_root=st.state_root if st is not None else None,
        balance=st.balances.get(s.robot) if st is not None else None,
        reputation=st.reputation.get(s.robot) if st is not None else None,
        mode=st.mode if st is not None else None,
        attack=attack,
        byzantine=s.robot in byzantine,
        final=st.final if st is not None else False,
        neighbours=list(st.neighbours) if st is not None else [],
        mempool=st.mempool if st is not None else None,
        blocks_kept=s.block_count,
        chain_blocks=s.chain_blocks,
        last_seen_t=s.last_sim_t,
        last_seen_wall=s.last_wall,
    )


@router.get("", response_model=list[NodeSummary])
def list_nodes(model: ReadModelDep) -> list[NodeSummary]:
    """Every node heard of, by id."""
    byz = model.byzantine()
    return [summary(s, byz) for s in model.nodes()]


@router.get("/{node_id}", response_model=NodeSummary)
def get_node(node: NodeDep, model: ReadModelDep) -> NodeSummary:
    """One node."""
    return summary(node, model.byzantine())


@router.get("/{node_id}/blocks", response_model=BlockPage)
def list_blocks(
    node: NodeDep,
    model: ReadModelDep,
    from_height: Annotated[int, Query(ge=0, description="lowest height")] = 0,
    limit: Annotated[int, Query(ge=1, le=MAX_CHAIN_BLOCKS, description="page size")] = 50,
) -> BlockPage:
    """Recent blocks of the node's canonical chain (the last 200 kept), ascending by height."""
    found = model.blocks(node.robot, from_height, limit + 1)
    more = len(found.blocks) > limit
    page = found.blocks[:limit]
    return BlockPage(
        node=node.robot,
        source=found.source,
        from_height=from_height,
        limit=limit,
        blocks=page,
        next_from_height=page[-1].height + 1 if more else None,
    )


@router.get("/{node_id}/blocks/{height_or_hash}", response_model=BlockDoc)
def get_block(
    node: NodeDep,
    model: ReadModelDep,
    height_or_hash: Annotated[str, Path(max_length=64, description="height or hex hash")],
) -> BlockDoc:
    """One recent block of the node's canonical chain by height (decimal) or hash (64 hex
    digits)."""
    if height_or_hash.isdecimal() and len(height_or_hash) <= MAX_HEIGHT_DIGITS:
        block = model.block(node.robot, height=int(height_or_hash))
    elif HASH.match(height_or_hash):
        block = model.block(node.robot, hash_=height_or_hash)
    else:
        raise HTTPException(
            422,
            detail="height_or_hash must be a decimal height or a 64-hex-digit hash",
        )
    if block is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"block {height_or_hash} not among node {node.robot}'s recent blocks",
        )
    return block


@router.get("/{node_id}/transactions/{tx_id}", response_model=TxLookup)
def get_transaction(
    node: NodeDep,
    model: ReadModelDep,
    tx_id: Annotated[str, Path(pattern=r"^[0-9a-fA-F]{64}$", description="hex tx id")],
) -> TxLookup:
    """A transaction in the node's recent canonical blocks, else in its gossip."""
    found = model.transaction(node.robot, tx_id)
    if found is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, detail=f"transaction {tx_id} unknown to node {node.robot}"
        )
    return TxLookup(
        node=node.robot, tx=found.tx, block_hash=found.block_hash, block_height=found.block_height
    )


@router.get("/{node_id}/loop-closures", response_model=LoopClosures)
def list_loop_closures(
    node: NodeDep,
    status_: Annotated[LoopClosureStatus | None, Query(alias="status")] = None,
) -> LoopClosures:
    """The contract's loop closures in the node's latest full status, optionally by status."""
    full = node.full_status
    records = (full.loop_closures or ()) if full is not None else ()
    counts = Counter(r.status for r in records)
    return LoopClosures(
        node=node.robot,
        t=full.t if full is not None else None,
        status=status_,
        counts={k: counts.get(k, 0) for k in ("pending", "validated", "refused")},
        items=[r for r in records if status_ is None or r.status == status_],
    )
