"""Pydantic models of the documents the dashboard reads (validated when ingested).

Shapes follow ``node.runtime.NodeRuntime.status_json`` (``status``), ``NodeRuntime._run_pgo``
(``estimate``) and ``node.wire.block_to_json`` / ``transaction_to_json`` (blocks and
transactions). Unknown extra fields are kept (``extra="allow"``) so newer nodes still show.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

LoopClosureStatus = Literal["pending", "validated", "refused"]


class _Doc(BaseModel):
    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)


class Head(_Doc):
    """A chain head."""

    height: int = Field(ge=0)
    hash: str
    total_difficulty: int = Field(ge=0)


class LoopClosureDoc(_Doc):
    """One contract record of a full status."""

    index: int
    scene: str
    sender: int
    sender_keyframe: int
    receiver: int
    receiver_keyframe: int
    transform: list[float]
    status: LoopClosureStatus
    security_level: int
    reason: str | None = None
    robot_sets: list[list[int]] = []
    tx_id: str
    block_height: int | None = None
    validated_height: int | None = None
    validated_t: float | None = None


class StatusDoc(_Doc):
    """A node's status (``robot/<id>/status``)."""

    type: Literal["status"]
    v: int
    robot: int
    t: float
    full: bool
    final: bool = False
    mode: str
    attack: str | None = None
    head: Head
    state_root: str
    balances: dict[int, int] = {}
    reputation: dict[int, int] = {}
    neighbours: list[int] = []
    mempool: int = 0
    counters: dict[str, int] = {}
    pose_graph: dict[int, int] = {}
    equivocations: int = 0
    loop_closures: list[LoopClosureDoc] | None = None


class EstimateDoc(_Doc):
    """A node's optimised map (``robot/<id>/estimate``); ``poses[robot]`` holds
    ``[keyframe, x, y, theta]`` rows."""

    type: Literal["estimate"]
    v: int
    robot: int
    t: float
    mode: str
    anchor: int
    poses: dict[int, list[tuple[int, float, float, float]]]
    included: list[int] = []
    excluded: list[int] = []
    loop_closures: list[list[float]] = []
    final: bool = False


class TxDoc(_Doc):
    """A transaction's JSON view (``node.wire.transaction_to_json``)."""

    tx_id: str = Field(min_length=64, max_length=64)
    kind: int
    sender: int
    nonce: int
    signature: str
    proposal: dict[str, Any] | None = None
    payload_error: str | None = None
    payload: str | None = None


class BlockDoc(_Doc):
    """A block's JSON view (``node.wire.block_to_json``)."""

    hash: str = Field(min_length=64, max_length=64)
    height: int = Field(ge=0)
    parent_hash: str
    timestamp_ms: int
    signer: int
    difficulty: int
    tx_root: str
    state_root: str
    signature: str
    transactions: list[TxDoc]
