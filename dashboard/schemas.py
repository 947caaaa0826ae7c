"""Pydantic response models of the dashboard API."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

from dashboard.documents import BlockDoc, LoopClosureStatus, TxDoc
from node.documents import Head, LoopClosureRecord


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
    chain_sync: dict[str, int]
    """Requests to the nodes' ``chain`` queryables, replies, new blocks, bad replies, expired."""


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
    """Blocks this node relayed on gossip that the dashboard keeps."""
    chain_blocks: int
    """Canonical blocks fetched from this node's ``chain`` queryable (0: none, e.g. a recording)."""
    last_seen_t: float | None
    last_seen_wall: float | None


class BlockPage(_Out):
    """Recent blocks of a node's canonical chain, ascending by height."""

    node: int
    source: Literal["chain", "gossip"]
    """``chain``: fetched from the node's ``chain`` queryable; ``gossip``: its chain as the
    gossiped blocks show it (a recording, or before the first fetch)."""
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
    items: list[LoopClosureRecord]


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
    """``poses``: ``[keyframe, x, y, theta]`` rows, ascending keyframe, evenly thinned to the
    map's ``max_points`` (first and last kept); ``total_poses`` before thinning."""

    robot: int
    poses: list[list[float]]
    """``[keyframe, x, y, theta]`` rows (lists, not tuples: OpenAPI 3.1 has no tuple items)."""
    total_poses: int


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


EndSource = Literal["estimate", "ground_truth"]
"""Where a loop-closure end point on the map comes from."""


class MapLoopClosure(_Out):
    """A contract loop closure of ``node``'s latest full status drawn between the optimised
    positions of its two keyframes (``[x, y]`` in the map's frame); an end whose keyframe the
    estimate lacks stands at its true pose (``*_end`` ``"ground_truth"``, aligned maps only).
    Its scene, keyframes and transform: ``/api/nodes/{node}/loop-closures`` (same ``index``)."""

    index: int
    status: LoopClosureStatus
    security_level: int
    sender: int
    receiver: int
    used: bool
    """In ``node``'s latest optimisation (its mode decides which closures it uses)."""
    sender_xy: list[float]
    receiver_xy: list[float]
    sender_end: EndSource
    receiver_end: EndSource


class MapScene(_Out):
    """A scene (place) at the mean position of the keyframes seen to observe it."""

    name: str
    x: float
    y: float
    observations: int


class MapView(_Out):
    """``node``'s latest estimate (in the ground-truth frame when ``aligned``), the ground
    truth of every keyframe known, current true positions, scenes, loop closures and the APE.

    Trajectories are thinned to ``max_points`` poses each; the APE uses every pose.
    ``loop_closure_edges`` holds the newest ``MAX_MAP_LOOP_CLOSURES`` whose two keyframes are in
    the estimate, of ``loop_closures_total`` in the node's latest full status.
    """

    node: int
    t: float | None
    mode: str | None
    included: list[int]
    excluded: list[int]
    aligned: bool
    max_points: int
    estimate: list[Trajectory]
    ground_truth: list[Trajectory]
    positions: list[RobotPosition]
    scenes: list[MapScene]
    loop_closures: list[list[float]]
    """The estimate's used loop closures: ``[sender, sender_kf, receiver, receiver_kf, dx, dy,
    dtheta]``."""
    loop_closure_edges: list[MapLoopClosure]
    loop_closures_total: int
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
    reorgs: int
    reorg_depth_max: int
    equivocations: int


class ForkBlock(_Out):
    """One of the competing blocks at a fork height."""

    hash: str
    signer: int


class Fork(_Out):
    """A height at which gossip carried more than one block."""

    height: int
    blocks: list[ForkBlock]


class Consensus(_Out):
    """Whether the nodes with a status agree on their head and state root, and the forks seen
    on gossip (``forks``: the highest ``MAX_FORKS_SHOWN`` of ``forks_seen``)."""

    nodes: int
    heads_agree: bool
    state_roots_agree: bool
    min_height: int | None
    max_height: int | None
    heads: list[NodeHead]
    forks_seen: int
    forks: list[Fork]


class RunInfo(_Out):
    """The run metadata published by the launcher (``known`` false: none yet)."""

    known: bool
    byzantine: list[int]
    metadata: dict[str, Any]
