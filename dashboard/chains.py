"""Chain logic over the node views: which blocks a node's chain holds, and what to sync.

A node's blocks come from its canonical tail when it was fetched (source ``"chain"``);
otherwise (a recording, or before the first reply) from gossip (source ``"gossip"``): the chain
found by walking parent hashes back from the head of the node's latest status through every
gossiped block, or, when that head was not gossiped, the blocks the node itself relayed, one per
height (the one seen last). Functions of ``dict[robot, NodeView]``; the read model calls them
under its lock.
"""

from __future__ import annotations

from collections.abc import Mapping

from dashboard.canonical import MAX_CHAIN_BLOCKS
from dashboard.documents import BlockDoc
from dashboard.node_views import BlockSlice, NodeView, SyncTarget, TxRecord

Views = Mapping[int, NodeView]


def gossiped(views: Views, block_hash: str) -> BlockDoc | None:
    """A block any node gossiped, by hash (hex)."""
    for view in views.values():
        block = view.blocks.get(block_hash)
        if block is not None:
            return block
    return None


def gossip_chain(views: Views, view: NodeView) -> list[BlockDoc]:
    """The node's chain per gossip, ascending (at most ``MAX_CHAIN_BLOCKS``)."""
    head = view.status.head.hash if view.status is not None else None
    block = gossiped(views, head) if head is not None else None
    if block is None:
        heights = sorted(view.by_height)[-MAX_CHAIN_BLOCKS:]
        return [view.blocks[view.by_height[h]] for h in heights]
    chain = [block]
    while len(chain) < MAX_CHAIN_BLOCKS and block.height > 0:
        parent = gossiped(views, block.parent_hash)
        if parent is None or parent.height != block.height - 1:
            break
        chain.append(parent)
        block = parent
    chain.reverse()
    return chain


def blocks(views: Views, view: NodeView, from_height: int, limit: int) -> BlockSlice:
    """The node's blocks with height >= ``from_height``, ascending, at most ``limit``."""
    if view.chain is not None and len(view.chain):
        return BlockSlice("chain", view.chain.blocks(from_height, limit))
    chain = [b for b in gossip_chain(views, view) if b.height >= from_height]
    return BlockSlice("gossip", chain[: max(limit, 0)])


def block(views: Views, view: NodeView, height: int | None, hash_: str | None) -> BlockDoc | None:
    """One of the node's blocks (as ``blocks`` serves them) by height or hash (hex)."""
    if view.chain is not None and len(view.chain):
        if hash_ is not None:
            return view.chain.by_hash(hash_)
        return view.chain.by_height(height) if height is not None else None
    for b in gossip_chain(views, view):
        if b.hash == hash_.lower() if hash_ is not None else b.height == height:
            return b
    return None


def transaction(views: Views, view: NodeView, tx_id: str) -> TxRecord | None:
    """A transaction in the node's blocks (as ``blocks`` serves them), else in its gossip."""
    if view.chain is not None and len(view.chain):
        holder = view.chain.block_of_tx(tx_id)
        candidates = [holder] if holder is not None else []
    else:
        candidates = gossip_chain(views, view)
    for b in candidates:
        for tx in b.transactions:
            if tx.tx_id == tx_id:
                return TxRecord(tx, b.hash, b.height)
    gossip = view.gossip_txs.get(tx_id)
    return TxRecord(gossip, None, None) if gossip is not None else None


def sync_target(robot: int, view: NodeView) -> SyncTarget | None:
    """What to ask the node's ``chain`` queryable (``None`` before its chain id and head)."""
    if view.chain_id is None or view.latest_head is None:
        return None
    height, head_hash = view.latest_head
    tip = view.chain.tip if view.chain is not None else None
    known = view.chain is not None and head_hash in view.chain
    return SyncTarget(
        robot, view.chain_id, height, head_hash, tip.hash if tip is not None else None, known
    )


def chain_locator(views: Views, view: NodeView, max_hashes: int) -> tuple[bytes, ...]:
    """The block locator to ask the node's ``chain`` queryable with: what we keep of its
    canonical chain (newest first), then the oldest block of its gossip chain so that a first
    fetch starts ``MAX_CHAIN_BLOCKS`` below its head rather than at genesis."""
    hashes = view.chain.locator(max_hashes - 1) if view.chain is not None else []
    gossip = gossip_chain(views, view)
    if gossip and gossip[0].hash not in hashes:
        hashes.append(gossip[0].hash)
    return tuple(bytes.fromhex(h) for h in hashes[:max_hashes])


def backs(views: Views, genesis_head: str, height: int, head_hash: str) -> bool:
    """True when a block held (gossiped or fetched, so verified) or the genesis is that head."""
    if height == 0:
        return head_hash == genesis_head
    held = gossiped(views, head_hash)
    if held is None:
        for view in views.values():
            if view.chain is not None and (held := view.chain.by_hash(head_hash)) is not None:
                break
    return held is not None and held.height == height
