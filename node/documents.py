"""The JSON documents about a node and a run: one frozen, typed definition each.

- ``NodeStatus`` (``robot/<id>/status``, and the ``robot/<id>/state`` query): the node's head,
  ledger figures and counters; with ``full`` also every contract record (``LoopClosureRecord``).
- ``Estimate`` (``robot/<id>/estimate``): the node's optimised map, ``poses[robot]`` rows
  ``(keyframe, x, y, theta)``, and the loop closures it used.
- ``RunInfo`` (``bftslam/<swarm>/run``): what the run is (robots, Byzantines, attack, mode, ...).

Each has ``to_json`` / ``from_json`` / ``json_schema`` (``node.jsondoc``): the node builds them,
the recorder's schemas, the dashboard, the evaluation and the experiments read them, and no
module parses these shapes another way. Pure: no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, NamedTuple

from node.jsondoc import JsonDocument, JsonObject, entries, wrapped

LoopClosureStatus = Literal["pending", "validated", "refused"]
VERSION = 2
"""Version 2: id-keyed objects and nested arrays became arrays of objects (message paths reach
them), and ``null`` fields are left out."""


class PoseRow(NamedTuple):
    """One pose of an estimate (JSON: ``{"keyframe", "x", "y", "theta"}``)."""

    keyframe: int
    x: float
    y: float
    theta: float


class LoopClosureRow(NamedTuple):
    """A loop closure an estimate used (JSON: an object of these fields)."""

    sender: int
    sender_keyframe: int
    receiver: int
    receiver_keyframe: int
    dx: float
    dy: float
    dtheta: float


@dataclass(frozen=True, kw_only=True)
class Head(JsonDocument):
    """A chain head: height, block hash (hex) and total difficulty."""

    OMIT_NULLS = True

    height: int
    hash: str
    total_difficulty: int

    def __post_init__(self) -> None:
        if self.height < 0 or self.total_difficulty < 0:
            raise ValueError("head height and total_difficulty must be >= 0")


@dataclass(frozen=True, kw_only=True)
class LoopClosureRecord(JsonDocument):
    """One record of the loop-closure contract, as a full status lists it."""

    OMIT_NULLS = True

    index: int
    scene: str
    sender: int
    sender_keyframe: int
    receiver: int
    receiver_keyframe: int
    transform: tuple[float, float, float]
    status: LoopClosureStatus
    security_level: int
    reason: str | None = None
    robot_sets: tuple[tuple[int, ...], ...] = field(default=(), metadata=wrapped("robots"))
    tx_id: str
    block_height: int | None = None
    validated_height: int | None = None
    validated_t: float | None = None

    @property
    def key(self) -> tuple[str, int, int, int, int]:
        """``(scene, sender, sender_keyframe, receiver, receiver_keyframe)``."""
        return (
            self.scene,
            self.sender,
            self.sender_keyframe,
            self.receiver,
            self.receiver_keyframe,
        )


@dataclass(frozen=True, kw_only=True)
class NodeStatus(JsonDocument):
    """A node's status: its head, ledger figures and counters (``full``: and every record)."""

    TYPE = "status"
    VERSION = VERSION
    OMIT_NULLS = True
    robot: int
    t: float
    full: bool
    final: bool = False
    mode: str
    attack: str | None = None
    head: Head
    state_root: str
    balances: dict[int, int] = field(default_factory=dict, metadata=entries("robot", "balance"))
    reputation: dict[int, int] = field(
        default_factory=dict, metadata=entries("robot", "reputation")
    )
    neighbours: tuple[int, ...] = ()
    mempool: int = 0
    counters: dict[str, int] = field(default_factory=dict, metadata=entries("name", "count"))
    pose_graph: dict[int, int] = field(default_factory=dict, metadata=entries("robot", "keyframes"))
    equivocations: int = 0
    loop_closures: tuple[LoopClosureRecord, ...] | None = None


@dataclass(frozen=True, kw_only=True)
class Estimate(JsonDocument):
    """A node's optimised map in ``mode``, anchored at robot ``anchor``'s first keyframe."""

    TYPE = "estimate"
    VERSION = VERSION
    OMIT_NULLS = True
    robot: int
    t: float
    mode: str
    anchor: int | None
    poses: dict[int, tuple[PoseRow, ...]] = field(metadata=entries("robot", "poses"))
    included: tuple[int, ...] = ()
    excluded: tuple[int, ...] = ()
    loop_closures: tuple[LoopClosureRow, ...] = ()
    final: bool = False
    converged: bool = True
    """False when the solver visibly failed (``MapEstimate.converged``); nodes publish only
    converged maps, so an experiment's scored estimate is the one that may carry False."""
    rejected_loop_closures: int = 0
    """Loop closures left out for their covariance (``node.mapping.covariance``)."""
    covariance_adjustments: dict[str, int] = field(default_factory=dict)
    """Covariances clamped into the sensor model's bounds, by kind."""


@dataclass(frozen=True, kw_only=True)
class RunInfo(JsonDocument):
    """What a run is: its swarm, robots, Byzantine ids and attack, mode, duration, seed and
    speed, its wall-clock start, and (``bftslam swarm``) the faults scheduled and injected."""

    TYPE = "run"
    VERSION = VERSION
    OMIT_NULLS = True
    swarm: str = ""
    robots: int | None = None
    byzantine: tuple[int, ...] = ()
    attack: str | None = None
    mode: str | None = None
    duration_s: float | None = None
    seed: int | None = None
    speed: float | None = None
    wall_start: float | None = None
    faults: JsonObject | None = None
