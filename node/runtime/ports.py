"""What the runtime needs from the outside world, as protocols: a store and an optimiser.

The runtime imports neither SQLite nor GTSAM: the drivers inject the implementations
(``node.store.BlockStore`` and ``node.mapping.pgo.optimise``; tests may pass fakes).

``NodeStore``: durable writes commit before they return (a block, a signed chunk or a keyframe
acknowledged survives kill -9); loads verify what they read and raise ``StoreCorrupted``.

``Optimiser``: ``(graph, loop_closures, anchor_robot=, robust=) -> MapEstimate`` whose
``used_loop_closures`` index ``loop_closures``; raises ``RuntimeError`` / ``ValueError`` when the
problem cannot be solved.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence
from typing import Protocol

from contracts.se2 import Matrix3, Pose2
from node.block import Block
from node.ledger import Ledger
from node.mapping.estimate import MapEstimate, RobustMode
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from node.transaction import Transaction


class NodeStore(Protocol):
    """A node's durable state: blocks, mempool, its own signed chunks and keyframes."""

    @property
    def path(self) -> object:
        """Where the store lives (named in ``StoreCorrupted`` messages)."""
        ...

    def load_ledger(self, mempool: bool = ...) -> Ledger:
        """The ledger rebuilt from the stored blocks (re-validated); with ``mempool`` also the
        stored mempool."""
        ...

    def load_mempool(self) -> Iterable[Transaction]:
        """The stored mempool (own backlog included), by transaction id."""
        ...

    def save_mempool(self, txs: list[Transaction]) -> None:
        """Replace the stored mempool with ``txs``."""
        ...

    def put_block(self, block: Block) -> None:
        """Store an accepted block."""
        ...

    def has_block(self, block_hash: bytes) -> bool:
        """True when the store holds ``block_hash``."""
        ...

    def put_chunk(self, owner: int, first_keyframe: int, data: bytes) -> None:
        """Store a signed pose-graph chunk (idempotent)."""
        ...

    def load_chunks(self) -> Iterable[bytes]:
        """The stored chunks' bytes, by owner and first keyframe."""
        ...

    def put_odometry(self, keyframe: int, odometry: Pose2, covariance: Matrix3) -> None:
        """Store one of the node's own keyframes as it arrives."""
        ...

    def load_odometry(self) -> Mapping[int, tuple[Pose2, Matrix3]]:
        """The node's own stored keyframes: ``keyframe -> (odometry, covariance)``."""
        ...


class Optimiser(Protocol):
    """Batch pose-graph optimisation of the anchor's component (``node.mapping.pgo.optimise``)."""

    def __call__(
        self,
        graph: PoseGraph,
        loop_closures: Sequence[LoopClosureEdge],
        *,
        anchor_robot: int,
        robust: RobustMode,
        known_inliers: Collection[int] = (),
    ) -> MapEstimate:
        """The estimate of ``graph`` with ``loop_closures`` (see the module docstring)."""
        ...
