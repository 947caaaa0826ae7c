"""Covariance sanity for the back end: what a pose-graph edge may claim about its own noise.

A covariance enters the factor graph as a weight (its inverse, the information matrix), so a
Byzantine sender who may pick it picks its edge's strength: a tiny covariance outvotes every
honest edge, an indefinite one is no Gaussian at all, 1e-100 on odometry makes every
Levenberg-Marquardt step look bad and the solver stops after 0 iterations. ``sanitise`` holds
every covariance to the sensor model of its kind of edge (``CovarianceBounds``):

1. It must be 9 finite floats forming a symmetric (relative tolerance 1e-9) positive-definite
   3x3, else it is ``invalid``.
2. It is normalised by the sensor model's nominal standard deviations ``s``:
   ``N = S^-1 C S^-1`` with ``S = diag(s)``, so that its eigenvalues ``lambda_i`` are unitless
   (1 = exactly the sensor model).
3. ``lambda_max > ceiling_ratio^2`` (looser than ``ceiling_ratio`` times the sensor model in some
   direction): ``too_loose``. The eigenvalues are clamped down to the ceiling in the returned
   matrix; the caller decides (a loop closure is left out, odometry is clamped).
4. Every ``lambda_i`` below ``max(floor_ratio^2, lambda_max / max_condition)`` is raised to it:
   ``floored``. An edge never claims to be more than ``1 / floor_ratio`` times as precise as the
   sensor model, and the condition number of ``N`` is at most ``max_condition``. Raising an
   eigenvalue only weakens the edge, so flooring is always safe.

Defaults: odometry's nominal sigmas 0.01 m / 0.01 rad per keyframe (the simulator's honest ones
are 3e-5..2e-3 m and ~4e-3 rad per 0.5 m keyframe, docs/simulator.md), loop closures' the front
end's 0.05 m / 0.01 rad; floor 1e-3 and ceiling 100 times those, condition number 1e6. None of
the simulator's honest covariances is changed.

No GTSAM here (``node.mapping.pgo`` applies it); numpy for the 3x3 eigen-decomposition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import cast

import numpy as np

from contracts.se2 import Matrix3


class CovarianceCheck(StrEnum):
    """What ``sanitise`` found."""

    OK = "ok"
    FLOORED = "floored"
    TOO_LOOSE = "too_loose"
    INVALID = "invalid"


@dataclass(frozen=True, slots=True)
class CovarianceBounds:
    """Admissible covariances of one kind of edge, relative to its sensor model.

    ``sigmas`` are the nominal standard deviations ``(x m, y m, theta rad)``; an eigenvalue of the
    normalised covariance (see the module docstring) must lie in
    ``[floor_ratio^2, ceiling_ratio^2]`` and the normalised condition number must not exceed
    ``max_condition``.
    """

    sigmas: tuple[float, float, float]
    floor_ratio: float = 1e-3
    ceiling_ratio: float = 100.0
    max_condition: float = 1e6

    def __post_init__(self) -> None:
        if not all(math.isfinite(s) and s > 0 for s in self.sigmas):
            raise ValueError(f"sigmas must be finite and > 0, got {self.sigmas}")
        if not 0 < self.floor_ratio < 1 < self.ceiling_ratio or not self.max_condition > 1:
            raise ValueError("need 0 < floor_ratio < 1 < ceiling_ratio and max_condition > 1")


ODOMETRY_BOUNDS = CovarianceBounds((0.01, 0.01, 0.01))
"""Odometry per keyframe (the ``DEFAULT_ODOMETRY_COVARIANCE`` sigmas)."""
LOOP_CLOSURE_BOUNDS = CovarianceBounds((0.05, 0.05, 0.01))
"""Loop closures (``pgo.DEFAULT_LOOP_CLOSURE_SIGMAS``, the front end's default)."""


def sanitise(
    covariance: Matrix3, bounds: CovarianceBounds
) -> tuple[Matrix3 | None, CovarianceCheck]:
    """``(covariance to use, what was found)``; the matrix is ``None`` when ``INVALID``.

    ``OK`` returns ``covariance`` itself; ``FLOORED`` and ``TOO_LOOSE`` return it with its
    normalised eigenvalues clamped into the bounds (``TOO_LOOSE`` wins when both apply).
    """
    if len(covariance) != 9 or not all(math.isfinite(v) for v in covariance):
        return None, CovarianceCheck.INVALID
    c = np.asarray(covariance, dtype=float).reshape(3, 3)
    scale = float(np.max(np.abs(c))) or 1.0
    if float(np.max(np.abs(c - c.T))) > 1e-9 * scale:
        return None, CovarianceCheck.INVALID
    s = np.asarray(bounds.sigmas, dtype=float)
    n = c / np.outer(s, s)
    n = 0.5 * (n + n.T)
    eigenvalues, vectors = np.linalg.eigh(n)
    if not np.all(np.isfinite(eigenvalues)) or eigenvalues[0] <= 0.0:
        return None, CovarianceCheck.INVALID
    ceiling = bounds.ceiling_ratio**2
    top = float(eigenvalues[-1])
    check = CovarianceCheck.TOO_LOOSE if top > ceiling else CovarianceCheck.OK
    top = min(top, ceiling)
    floor = max(bounds.floor_ratio**2, top / bounds.max_condition)
    clamped = np.clip(eigenvalues, floor, ceiling)
    if check is CovarianceCheck.OK:
        if np.array_equal(clamped, eigenvalues):
            return covariance, CovarianceCheck.OK
        check = CovarianceCheck.FLOORED
    fixed = (vectors * clamped) @ vectors.T * np.outer(s, s)
    fixed = 0.5 * (fixed + fixed.T)
    return cast(Matrix3, tuple(float(v) for v in fixed.reshape(9))), check
