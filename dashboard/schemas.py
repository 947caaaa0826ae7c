"""Pydantic response models of the dashboard API."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict

from dashboard.documents import BlockDoc, Head, LoopClosureDoc, LoopClosureStatus, TxDoc


class _Out(BaseModel):
    model_config = ConfigDict(frozen=True)


class Health(_Out):
    """Liveness and ingestion counters."""

    status: str
    swarm: str | None
    messages: int
    nodes: int
    sim_t: float | None
    dropped: dict[str, int]


class NodeSummary(_Out):
    """One node as the nodes list shows it (``None`` fields: no status yet)."""

    id: int
    head: Head | None
    state_root: str | None
    balance: int | None
    reputation: int | None
    mode: str | None
    attack: str | None
    byzantine: bool
    final: bool
    neighbours: list[int]
    mempool: int | None
    blocks_kept: int
    last_seen_t: float | None
    last_seen_wall: float | None


class BlockPage(_Out):
    """Recent blocks of a node, ascending by height."""

    node: int
    from_height: int
    limit: int
    blocks: list[BlockDoc]
    next_from_height: int | None


class TxLookup(_Out):
    """A transaction and the block holding it (``None``: only seen in gossip)."""

    node: int
    tx: TxDoc
    block_hash: str | None
    block_height: int | None


class LoopClosures(_Out):
    """Loop closures of a node's latest full status (``t`` ``None``: none published yet)."""

    node: int
    t: float | None
    status: LoopClosureStatus | None
    counts: dict[str, int]
    items: list[LoopClosureDoc]


class ReputationEntry(_Out):
    """One robot's reputation and balance in a node's contract state."""

    robot: int
    reputation: int
    balance: int
    byzantine: bool


class Reputation(_Out):
    """Reputation and balances as seen by ``node``."""

    node: int
    t: float
    entries: list[ReputationEntry]


class Trajectory(_Out):
    """``poses``: ``[keyframe, x, y, theta]`` rows, ascending keyframe."""

    robot: int
    poses: list[list[float]]
    """``[keyframe, x, y, theta]`` rows (lists, not tuples: OpenAPI 3.1 has no tuple items)."""


class RobotPosition(_Out):
    """A robot's current true pose."""

    robot: int
    t: float
    x: float
    y: float
    theta: float


class ApeSummary(_Out):
    """Translation APE of the estimate after one joint alignment to ground truth."""

    rmse: float
    mean: float
    max: float
    matched: int
    per_robot_rmse: dict[int, float]
    unmatched_robots: list[int]


class MapView(_Out):
    """``node``'s latest estimate (in the ground-truth frame when ``aligned``), the ground
    truth of every keyframe known, current true positions and the APE."""

    node: int
    t: float | None
    mode: str | None
    included: list[int]
    excluded: list[int]
    aligned: bool
    estimate: list[Trajectory]
    ground_truth: list[Trajectory]
    positions: list[RobotPosition]
    loop_closures: list[list[float]]
    ape: ApeSummary | None
    byzantine: list[int]


class Proximity(_Out):
    """The latest proximity graph (``t`` ``None``: none yet)."""

    t: float | None
    edges: list[list[int]]
    """``[a, b]`` pairs of robots in radio range, ``a < b``."""


class NodeHead(_Out):
    """A node's head and state root in the consensus view."""

    node: int
    t: float
    height: int
    hash: str
    total_difficulty: int
    state_root: str


class Consensus(_Out):
    """Whether the nodes with a status agree on their head and state root."""

    nodes: int
    heads_agree: bool
    state_roots_agree: bool
    min_height: int | None
    max_height: int | None
    heads: list[NodeHead]


class RunInfo(_Out):
    """The run metadata published by the launcher (``known`` false: none yet)."""

    known: bool
    byzantine: list[int]
    metadata: dict[str, Any]
