"""Contract parameters, fixed in the genesis of a swarm."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from contracts.errors import ContractError

# 99.99 % quantile of the chi-square distribution with 3 degrees of freedom: an honest
# triangle is refused once in 10,000.
CHI2_3DOF_9999 = 21.108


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
    """

    security_threshold: int = 1
    translation_tolerance: float = 0.5
    rotation_tolerance: float = 0.08
    chi2_threshold: float = CHI2_3DOF_9999
    initial_balance: int = 100
    stake: int = 1
    reward: int = 1

    def __post_init__(self) -> None:
        for name in ("security_threshold", "initial_balance", "stake", "reward"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ContractError(f"{name} must be an integer")
            if not -(2**63) <= value < 2**63:
                raise ContractError(f"{name} must fit in 64 bits")
        if self.security_threshold >= 2**32:
            raise ContractError("security_threshold must be below 2**32")
        for name in ("translation_tolerance", "rotation_tolerance", "chi2_threshold"):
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
