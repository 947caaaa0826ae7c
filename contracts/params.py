"""Contract parameters, fixed in the genesis of a swarm."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from contracts.errors import ContractError

# 99.99 % quantile of the chi-square distribution with 3 degrees of freedom: an honest
# triangle is refused once in 10,000.
CHI2_3DOF_9999 = 21.108


_FLOAT_FIELDS = (
    "translation_tolerance",
    "rotation_tolerance",
    "chi2_threshold",
    "sensor_sigma_translation",
    "sensor_sigma_rotation",
    "covariance_ratio",
    "max_condition",
    "cycle_sigma_max",
    "odometry_variance_floor",
    "odometry_variance_ceiling",
    "odometry_max_condition",
)


@dataclass(frozen=True, slots=True)
class ContractParams:
    """Tunable rules of the loop-closure contract.

    Defaults accept honest measurements with ~0.05 m / 0.01 rad noise per edge (the cycle
    residual of three such edges has a per-axis std of about 0.1 m including the rotation
    noise times a lever arm of up to 4 m; 0.5 m is ~5 sigma on the norm) and refuse a 0.9 m
    error.

    - ``security_threshold``: a loop closure is validated at this security level or above.
    - ``translation_tolerance`` (m) and ``rotation_tolerance`` (rad): hard gate on the norm of the
      cycle residual's translation and on its wrapped rotation.
    - ``chi2_threshold``: when all three edges of a triangle carry a covariance, the squared
      Mahalanobis norm of the residual must also be below this; ``0`` disables the gate.
    - ``initial_balance``, ``stake``, ``reward``: token economics (integers).
    - ``sensor_sigma_translation`` (m), ``sensor_sigma_rotation`` (rad): the loop-closure
      sensor model's nominal standard deviations; ``covariance_ratio``: a proposal's
      covariance must have each standard deviation within ``[sigma / ratio, sigma * ratio]``
      (``0``: no floors or ceilings); ``max_condition``: bound on the condition number of its
      correlation matrix (``contracts.covariance``).
    - ``negative_evidence``: record failed cycles and act on them (``contracts.evidence``;
      ``False``: the thesis's rules). ``dispute_min_failures``: failed mutual pairs between
      two robots (and more than their passed ones) before they dispute each other;
      ``flag_min_accusers``: credible robots disputing a sender, and more than agree with it,
      before it is flagged; ``refute_witnesses``: distinct third parties whose conclusive
      failed cycles refute a proposal; ``strike_limit``: refuted proposals that flag a sender.
    - ``odometry_cycles`` (opt-in): also close cycles through the robots' signed odometry
      (``contracts.cycles``; needs ``negative_evidence``): pairwise consistency of two closures
      of one robot pair by its two robots, and triangles of three robots whose keyframes are at
      most ``max_odometry_span`` keyframes apart on each robot; a cycle counts only when its
      translation standard deviations are at most ``cycle_sigma_max`` (m);
      ``max_cycle_candidates``: nearest candidates examined per third robot.
      ``odometry_variance_floor`` / ``_ceiling`` / ``odometry_max_condition``: sanity of a
      committed increment's covariance (``contracts.covariance.variance_problem``).
    """

    security_threshold: int = 1
    translation_tolerance: float = 0.5
    rotation_tolerance: float = 0.08
    chi2_threshold: float = CHI2_3DOF_9999
    initial_balance: int = 100
    stake: int = 1
    reward: int = 1
    sensor_sigma_translation: float = 0.05
    sensor_sigma_rotation: float = 0.01
    covariance_ratio: float = 10.0
    max_condition: float = 1e4
    negative_evidence: bool = True
    dispute_min_failures: int = 2
    flag_min_accusers: int = 3
    refute_witnesses: int = 2
    strike_limit: int = 3
    odometry_cycles: bool = False
    max_odometry_span: int = 200
    cycle_sigma_max: float = 0.15
    max_cycle_candidates: int = 8
    odometry_variance_floor: float = 1e-12
    odometry_variance_ceiling: float = 1.0
    odometry_max_condition: float = 1e6

    @classmethod
    def thesis(cls, **overrides: Any) -> ContractParams:
        """The thesis's literal rules: triangles only, no negative evidence, no covariance
        floors or ceilings (a covariance must still be positive definite)."""
        values: dict[str, Any] = {
            "negative_evidence": False,
            "covariance_ratio": 0.0,
        }
        values.update(overrides)
        return cls(**values)

    def __post_init__(self) -> None:
        for name in ("negative_evidence", "odometry_cycles"):
            if not isinstance(getattr(self, name), bool):
                raise ContractError(f"{name} must be a boolean")
        for name in (
            "security_threshold",
            "initial_balance",
            "stake",
            "reward",
            "dispute_min_failures",
            "flag_min_accusers",
            "refute_witnesses",
            "strike_limit",
            "max_odometry_span",
            "max_cycle_candidates",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ContractError(f"{name} must be an integer")
            if not -(2**63) <= value < 2**63:
                raise ContractError(f"{name} must fit in 64 bits")
        if self.security_threshold >= 2**32:
            raise ContractError("security_threshold must be below 2**32")
        for name in _FLOAT_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ContractError(f"{name} must be a number")
            if not -1e308 < value < 1e308:  # excludes NaN, infinities and huge integers
                raise ContractError(f"{name} must be finite")
        if self.security_threshold < 1:
            raise ContractError("security_threshold must be >= 1")
        if not self.translation_tolerance > 0 or not self.rotation_tolerance > 0:
            raise ContractError("tolerances must be positive")
        if not self.chi2_threshold >= 0:
            raise ContractError("chi2_threshold must be >= 0")
        if self.initial_balance < 0 or self.stake < 0 or self.reward < 0:
            raise ContractError("initial_balance, stake and reward must be >= 0")
        if not self.sensor_sigma_translation > 0 or not self.sensor_sigma_rotation > 0:
            raise ContractError("sensor sigmas must be positive")
        if not (self.covariance_ratio == 0 or self.covariance_ratio >= 1):
            raise ContractError("covariance_ratio must be 0 (off) or >= 1")
        if not self.max_condition > 3:
            raise ContractError("max_condition must be > 3")
        for name in ("dispute_min_failures", "flag_min_accusers", "refute_witnesses"):
            if not 1 <= getattr(self, name) < 2**16:
                raise ContractError(f"{name} must be in 1..65535")
        if not 1 <= self.strike_limit < 2**32:
            raise ContractError("strike_limit must be in 1..2**32-1")
        for name in ("max_odometry_span", "max_cycle_candidates"):
            if not 1 <= getattr(self, name) < 2**16:
                raise ContractError(f"{name} must be in 1..65535")
        if not self.cycle_sigma_max > 0:
            raise ContractError("cycle_sigma_max must be positive")
        if not 0 < self.odometry_variance_floor < self.odometry_variance_ceiling:
            raise ContractError("need 0 < odometry_variance_floor < odometry_variance_ceiling")
        if not self.odometry_max_condition > 3:
            raise ContractError("odometry_max_condition must be > 3")

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ContractParams:
        """Build from a dict; unknown keys raise ``ContractError``."""
        if not isinstance(data, dict):
            raise ContractError("contract parameters must be a JSON object")
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ContractError(f"unknown contract parameters: {sorted(unknown)}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise ContractError(str(exc)) from exc
