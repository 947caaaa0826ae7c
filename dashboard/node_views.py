"""What the dashboard keeps per node, and the frozen snapshots it serves.

``NodeView`` is one node's mutable state (owned by the read model, under its lock): its latest
status, full status and estimate, its last ``MAX_BLOCKS`` gossiped blocks (by hash, and one per
height), its last ``MAX_GOSSIP_TXS`` gossiped transactions, its chain id and latest head, and
its canonical tail fetched from its ``chain`` queryable. Every collection is bounded.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Literal

from dashboard.canonical import CanonicalChain
from dashboard.documents import BlockDoc, TxDoc
from node.documents import Estimate, NodeStatus

MAX_BLOCKS = 200
"""Blocks kept per publishing robot."""
MAX_GOSSIP_TXS = 1000
"""Gossiped (not necessarily mined) transactions kept per publishing robot."""

Pose = tuple[float, float, float]
BlockSource = Literal["chain", "gossip"]


@dataclass(frozen=True, slots=True)
class Position:
    """A robot's true pose at simulated time ``t``."""

    t: float
    x: float
    y: float
    theta: float


@dataclass(frozen=True, slots=True)
class TxRecord:
    """A transaction's JSON view and the block that holds it (``None`` when only gossiped)."""

    tx: TxDoc
    block_hash: str | None
    block_height: int | None


@dataclass(frozen=True, slots=True)
class BlockSlice:
    """A node's blocks, ascending, and where they came from (``dashboard.read_model``)."""

    source: BlockSource
    blocks: list[BlockDoc]


@dataclass(frozen=True, slots=True)
class SyncTarget:
    """What to ask a node's ``chain`` queryable: its chain id and latest announced head, and
    what we hold of its canonical chain (``tip`` hex hash, ``None``: nothing yet)."""

    robot: int
    chain_id: bytes
    head_height: int
    head_hash: str
    tip: str | None
    head_known: bool
    """True when the announced head is already in the kept canonical tail."""


@dataclass
class NodeView:
    """One node's state in the read model (mutable; only under the model's lock)."""

    status: NodeStatus | None = None
    full_status: NodeStatus | None = None
    estimate: Estimate | None = None
    blocks: OrderedDict[str, BlockDoc] = field(default_factory=OrderedDict)
    by_height: dict[int, str] = field(default_factory=dict)
    tx_in_block: dict[str, str] = field(default_factory=dict)
    gossip_txs: OrderedDict[str, TxDoc] = field(default_factory=OrderedDict)
    chain: CanonicalChain | None = None
    chain_id: bytes | None = None
    latest_head: tuple[int, str] | None = None
    last_sim_t: float | None = None
    last_wall: float | None = None

    def add_block(self, block: BlockDoc) -> None:
        """Keep ``block`` (the newest ``MAX_BLOCKS``; a height shows the last one seen)."""
        h = block.hash
        if h in self.blocks:
            self.blocks.move_to_end(h)
        else:
            self.blocks[h] = block
            for tx in block.transactions:
                self.tx_in_block[tx.tx_id] = h
        self.by_height[block.height] = h
        while len(self.blocks) > MAX_BLOCKS:
            old_hash, old = self.blocks.popitem(last=False)
            for tx in old.transactions:
                if self.tx_in_block.get(tx.tx_id) == old_hash:
                    del self.tx_in_block[tx.tx_id]
            if self.by_height.get(old.height) == old_hash:
                del self.by_height[old.height]
                for other_hash, other in reversed(self.blocks.items()):
                    if other.height == old.height:
                        self.by_height[old.height] = other_hash
                        break

    def add_gossip_tx(self, tx: TxDoc) -> None:
        """Keep ``tx`` (the newest ``MAX_GOSSIP_TXS``)."""
        self.gossip_txs[tx.tx_id] = tx
        self.gossip_txs.move_to_end(tx.tx_id)
        while len(self.gossip_txs) > MAX_GOSSIP_TXS:
            self.gossip_txs.popitem(last=False)

    def set_status(self, status: NodeStatus) -> None:
        """The node's latest status (and latest full one)."""
        self.status = status
        self.latest_head = (status.head.height, status.head.hash)
        if status.full and status.loop_closures is not None:
            self.full_status = status

    def seen_at(self, sim_t: float | None, wall: float) -> None:
        """The node was heard of at simulated time ``sim_t`` (never moves back) and ``wall``."""
        if sim_t is not None and (self.last_sim_t is None or sim_t >= self.last_sim_t):
            self.last_sim_t = sim_t
        self.last_wall = wall


@dataclass(frozen=True, slots=True)
class NodeSnapshot:
    """What the read model holds about one node (frozen documents, shared)."""

    robot: int
    status: NodeStatus | None
    full_status: NodeStatus | None
    estimate: Estimate | None
    block_count: int
    last_sim_t: float | None
    last_wall: float | None
    chain_blocks: int = 0
    """Canonical blocks fetched from the node's ``chain`` queryable and kept."""

    @classmethod
    def of(cls, robot: int, view: NodeView) -> NodeSnapshot:
        """The snapshot of ``view``."""
        return cls(
            robot,
            view.status,
            view.full_status,
            view.estimate,
            len(view.blocks),
            view.last_sim_t,
            view.last_wall,
            len(view.chain) if view.chain is not None else 0,
        )
