"""Covariance sanity: what the contract accepts as a measurement's 3x3 covariance.

A covariance is the sender's claim of how far to trust its measurement, and the chi-square gate
and the optimiser both believe it. So a sender could widen it (diagonal 100: every cycle passes
the gate), make it indefinite with a positive determinant (``r^T S^-1 r`` negative: the gate
passes anything, and a back end that swaps it for a default weighs the false edge strongly) or
shrink it (1e-100: the edge outweighs everything). ``covariance_problem`` refuses all three with
arithmetic only (``+ - * /`` in IEEE-754, so every node decides the same way):

1. **Finite and symmetric** (``|S_ij - S_ji| <= 1e-9 (1 + |S_ij|)``).
2. **Floors and ceilings relative to the sensor model**: each standard deviation lies within
   ``[sigma / ratio, sigma * ratio]`` of the nominal ``sigma`` of its axis (translation for
   x and y, rotation for theta), i.e. each variance within ``[sigma^2 / ratio^2,
   sigma^2 ratio^2]``.
3. **Positive definite with a bounded condition number**, on the correlation matrix
   ``C = D^-1/2 S D^-1/2`` (unit-free; ``D`` the diagonal): ``C - (3 / kappa) I`` must be
   positive definite (Sylvester's criterion: its three leading principal minors positive). As
   ``lambda_max(C) <= trace(C) = 3``, this gives ``lambda_min(C) > 3 / kappa >=
   lambda_max(C) / kappa``: ``C`` is positive definite (so is ``S``) with condition number
   below ``kappa``. It refuses an indefinite matrix whatever the sign of its determinant.

Shapes: a covariance is 9 floats, row-major, ordered (x, y, theta) (``contracts.se2``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def covariance_problem(
    cov: Sequence[float],
    sigma_translation: float,
    sigma_rotation: float,
    ratio: float,
    max_condition: float,
) -> str | None:
    """Why ``cov`` is not an acceptable covariance, or ``None`` when it is.

    ``sigma_translation`` (m) and ``sigma_rotation`` (rad) are the nominal standard deviations
    of the sensor model; ``ratio`` (> 1) bounds each axis's standard deviation to
    ``[sigma / ratio, sigma * ratio]`` (``ratio <= 0``: no floors or ceilings);
    ``max_condition`` bounds the condition number of the correlation matrix.
    """
    if len(cov) != 9 or not all(math.isfinite(v) for v in cov):
        return "not_finite"
    for r, c in ((0, 1), (0, 2), (1, 2)):
        a, b = cov[3 * r + c], cov[3 * c + r]
        if abs(a - b) > 1e-9 * (1.0 + abs(a)):
            return "not_symmetric"
    sxx, syy, stt = cov[0], cov[4], cov[8]
    if not (sxx > 0.0 and syy > 0.0 and stt > 0.0):
        return "not_positive_definite"
    if ratio > 0.0:
        bounds = (
            (sxx, sigma_translation),
            (syy, sigma_translation),
            (stt, sigma_rotation),
        )
        for variance, sigma in bounds:
            nominal = sigma * sigma
            if variance < nominal / (ratio * ratio):
                return "below_floor"
            if variance > nominal * ratio * ratio:
                return "above_ceiling"
    return correlation_problem(cov, max_condition)


def correlation_problem(cov: Sequence[float], max_condition: float) -> str | None:
    """``None`` when ``cov`` (positive diagonal) is positive definite with a correlation matrix
    of condition number below ``max_condition``; else the reason (module docstring, rule 3)."""
    sxx, syy, stt = cov[0], cov[4], cov[8]
    # Correlations r_ij = S_ij / sqrt(S_ii S_jj); their squares and products need no root
    # except for the sign-carrying r_xy r_xt r_yt term, computed as S_xy S_xt S_yt / (..).
    sxy, sxt, syt = cov[1], cov[2], cov[5]
    shift = 3.0 / max_condition
    d = 1.0 - shift  # the diagonal of C - shift I
    if not d > 0.0:
        return "ill_conditioned"
    rxy2 = sxy * sxy / (sxx * syy)
    rxt2 = sxt * sxt / (sxx * stt)
    ryt2 = syt * syt / (syy * stt)
    minor2 = d * d - rxy2
    if not minor2 > 0.0:
        return "ill_conditioned" if 1.0 - rxy2 > 0.0 else "not_positive_definite"
    triple = sxy * sxt * syt / (sxx * syy * stt)  # r_xy r_xt r_yt
    minor3 = d * d * d + 2.0 * triple - d * (rxy2 + rxt2 + ryt2)
    if not minor3 > 0.0:
        det_c = 1.0 + 2.0 * triple - (rxy2 + rxt2 + ryt2)
        return "ill_conditioned" if det_c > 0.0 and 1.0 - rxy2 > 0.0 else "not_positive_definite"
    return None


def variance_problem(
    cov: Sequence[float], floor: float, ceiling: float, max_condition: float
) -> str | None:
    """Covariance sanity with absolute variance bounds (signed odometry, whose model depends
    on the motion): finite, symmetric, every diagonal entry in ``[floor, ceiling]``, and the
    correlation rule of ``correlation_problem``."""
    if len(cov) != 9 or not all(math.isfinite(v) for v in cov):
        return "not_finite"
    for r, c in ((0, 1), (0, 2), (1, 2)):
        a, b = cov[3 * r + c], cov[3 * c + r]
        if abs(a - b) > 1e-9 * (1.0 + abs(a)):
            return "not_symmetric"
    for variance in (cov[0], cov[4], cov[8]):
        if not variance > 0.0:
            return "not_positive_definite"
        if variance < floor:
            return "below_floor"
        if variance > ceiling:
            return "above_ceiling"
    return correlation_problem(cov, max_condition)
