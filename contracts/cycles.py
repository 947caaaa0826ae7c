"""Cycles of loop closures through the robots' signed odometry (PCM-style consistency).

A cycle is a sequence of relative poses ``T_1 ... T_n`` (loop closures, inverted when walked
backwards, and odometry segments from ``contracts.odometry``) that should compose to the
identity. First order, with body-frame covariances ``S_i`` (right perturbation),

    R = T_1 T_2 ... T_n,    Sigma_R = sum_i Ad(T_{i+1} ... T_n)^-1 S_i Ad(T_{i+1} ... T_n)^-T

(moving each perturbation to the right end of the product; Barfoot & Furgale 2014, sec. III).
``cycle_gate`` fails a cycle when ``r^T Sigma_R^-1 r > chi2_threshold`` (``r`` the residual's
``(x, y, theta)``), and accepts it when below and the cycle is *informative*: its translation
standard deviations are at most ``max_sigma``, so that an error much larger than that can never
hide in odometry drift or in the lever arm of a long transform. A cycle that passes without
being informative decides nothing (``None``); one that fails under a wide covariance fails.

Pairwise consistency (Mangelson et al., "Pairwise Consistent Measurement Set Maximization for
Robust Multi-robot Map Merging", ICRA 2018): two loop closures between robots A and B,
``z1: a1 -> b1`` and ``z2: b2 -> a2``, are consistent when the cycle
``z1 * odom_B(b1, b2) * z2 * odom_A(a2, a1)`` passes the gate; the mutual pair is the case
``b1 = b2``, ``a1 = a2``. Triangles through odometry: ``z1: a1 -> b1``, ``z2: b2 -> c1``,
``z3: c2 -> a2`` and the cycle ``z1 odom_B(b1, b2) z2 odom_C(c1, c2) z3 odom_A(a2, a1)``.
"""

from __future__ import annotations

from collections.abc import Sequence

from contracts.se2 import (
    IDENTITY,
    Matrix3,
    Pose2,
    mahalanobis_squared,
    mat3_add,
    mat3_congruence,
    se2_adjoint,
    se2_compose,
    se2_inverse,
)

ZERO: Matrix3 = (0.0,) * 9


def cycle_residual_covariance(pieces: Sequence[tuple[Pose2, Matrix3]]) -> tuple[Pose2, Matrix3]:
    """``(R, Sigma_R)`` of the cycle ``pieces`` = ``[(T_i, S_i), ...]`` (module docstring)."""
    # Walk from the right end: suffix = T_{i+1} ... T_n.
    suffix, sigma = IDENTITY, ZERO
    for t, s in reversed(pieces):
        sigma = mat3_add(sigma, mat3_congruence(se2_adjoint(se2_inverse(suffix)), s))
        suffix = se2_compose(t, suffix)
    return suffix, sigma


def inverse_piece(t: Pose2, s: Matrix3) -> tuple[Pose2, Matrix3]:
    """A loop closure walked backwards: ``(T^-1, Ad(T) S Ad(T)^T)``."""
    return se2_inverse(t), mat3_congruence(se2_adjoint(t), s)


def cycle_gate(
    pieces: Sequence[tuple[Pose2, Matrix3]], chi2_threshold: float, max_sigma: float
) -> bool | None:
    """``False``: the cycle fails the chi-square gate; ``True``: it passes and is informative
    (translation variances at most ``max_sigma^2``); ``None``: it passes but is not
    informative, or its covariance is singular."""
    residual, sigma = cycle_residual_covariance(pieces)
    d2 = mahalanobis_squared(residual, sigma)
    if d2 is None or not d2 >= 0.0:
        return None
    if d2 > chi2_threshold:
        return False  # fails even under a wide covariance: conclusive at the same level
    limit = max_sigma * max_sigma
    if not (sigma[0] <= limit and sigma[4] <= limit):
        return None
    return True
