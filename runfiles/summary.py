"""``RunSummary``: the evaluation of one run from one node's point of view (``summary.json``).

One frozen, typed definition (``node.jsondoc``): ``bftslam.evaluation.run.evaluate`` builds it,
``bftslam evaluate`` and ``bftslam swarm`` write its ``to_json``, the experiments read its fields
(``deterministic_json`` leaves out the wall-clock values and the recording). Pure: no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from node.jsondoc import OMIT_NONE, JsonDocument, JsonObject

WALL_CLOCK_FIELDS = ("wall_s", "realtime_factor", "recording")
"""What ``deterministic_json`` leaves out: it differs between two runs of one seed."""


@dataclass(frozen=True, kw_only=True)
class ApeSummary(JsonDocument):
    """Translation APE statistics (metres) over ``count`` keyframes; ``None`` when none."""

    rmse: float | None
    mean: float | None
    median: float | None
    std: float | None
    min: float | None
    max: float | None
    count: int

    @classmethod
    def empty(cls) -> ApeSummary:
        """No keyframe matched."""
        return cls(rmse=None, mean=None, median=None, std=None, min=None, max=None, count=0)


@dataclass(frozen=True, kw_only=True)
class Coverage(JsonDocument):
    """How many honest ground-truth keyframes the node's map holds."""

    honest_keyframes_in_map: float | None
    honest_keyframes: int
    in_map: int


@dataclass(frozen=True, kw_only=True)
class LatencyStats(JsonDocument):
    """Seconds from a loop closure's measurement to its validation."""

    median: float | None
    mean: float | None
    max: float | None
    count: int


@dataclass(frozen=True, kw_only=True)
class LoopClosureSummary(JsonDocument):
    """The contract's loop closures as the node's full status lists them (the experiments add
    the Byzantine closures validated that are wrong: ``byzantine_validated_harmful*``)."""

    proposed: int
    validated: int
    refused: int
    pending: int
    approved_share: float | None
    byzantine_proposed: int
    byzantine_validated: int
    byzantine_validated_multi: int
    latency_s: LatencyStats
    byzantine_validated_harmful: int | None = field(default=None, metadata=OMIT_NONE)
    byzantine_validated_harmful_not_chance: int | None = field(default=None, metadata=OMIT_NONE)


@dataclass(frozen=True, kw_only=True)
class ChainSummary(JsonDocument):
    """The node's head and whether every node's last status agrees with it."""

    height: int | None
    head: str | None
    heads_agree: bool | None
    state_roots_agree: bool | None
    nodes: int
    heights: dict[int, int | None]


@dataclass(frozen=True, kw_only=True)
class DeadReckoningSummary(JsonDocument):
    """What dead reckoning would give over the same run: every honest robot's odometry from its
    true start, scored like a map (``rmse`` over ``keyframes``; ``None`` without odometry)."""

    rmse: float | None
    keyframes: int


@dataclass(frozen=True, kw_only=True)
class RecordingSummary(JsonDocument):
    """The recording evaluated: file, messages read, messages skipped by reason."""

    file: str
    messages: int
    skipped: dict[str, int]


@dataclass(frozen=True, kw_only=True)
class RunSummary(JsonDocument):
    """The evaluation of a run: APE of ``node``'s map against ground truth (one joint
    alignment; ``ape_honest`` over honest robots), coverage, loop closures, ledger figures,
    chain agreement, drops and (with a fault schedule) the ``faults`` section."""

    swarm: str
    mode: str | None
    robots: int | None
    byzantine: tuple[int, ...]
    attack: str | None
    duration_s: float | None
    seed: int | None
    node: int
    estimate_t: float | None
    estimate_mode: str | None
    ape: ApeSummary
    ape_honest: ApeSummary
    per_robot: dict[int, ApeSummary]
    coverage: Coverage
    excluded_robots: tuple[int, ...]
    loop_closures: LoopClosureSummary
    security_levels: dict[int, int]
    reputation: dict[int, int]
    balances: dict[int, int]
    chain: ChainSummary
    wall_s: float | None = None
    realtime_factor: float | None = None
    dropped: dict[str, int]
    dropped_total: int
    out_of_range_deliveries: int = 0
    """Peers' gossip the nodes refused as out of range (``dropped:out_of_range``): with
    neighbour-only delivery, only what a neighbour sent before it left range and the node
    handled after (``out_of_range_in_flight`` of them over Zenoh)."""
    out_of_range_in_flight: int = 0
    recording: RecordingSummary | None = field(default=None, metadata=OMIT_NONE)
    faults: JsonObject | None = field(default=None, metadata=OMIT_NONE)
    deadreckoning: DeadReckoningSummary | None = field(default=None, metadata=OMIT_NONE)
    estimate_converged: bool | None = field(default=None, metadata=OMIT_NONE)
    dataset: JsonObject | None = field(default=None, metadata=OMIT_NONE)
    """A dataset replay's own figures (``bftslam.experiment.dataset``): the source, the honest
    inter-robot closures validated, and the solve of this mode's map."""

    def deterministic_json(self) -> dict[str, Any]:
        """``to_json`` without ``WALL_CLOCK_FIELDS``: equal for two runs of one seed."""
        return {k: v for k, v in self.to_json().items() if k not in WALL_CLOCK_FIELDS}
