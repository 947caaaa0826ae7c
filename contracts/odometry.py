"""Signed odometry commitments: each robot's own keyframe increments, on chain.

A robot commits its odometry (``COMMIT_ODOMETRY`` transactions, executed into
``LoopClosureContract.commit_odometry``) as consecutive keyframe increments
``u_k = inv(P_{k-1}) P_k`` with their body-frame covariances ``S_k`` (right perturbation, the
convention of ``contracts.se2``), keyframe 1 first. The contract can then close cycles through
a robot's trajectory between two keyframes: ``segment(a, b)`` composes the increments with the
covariance grown along the way,

    T_{a,k} = T_{a,k-1} u_k,    Sigma_{a,k} = Ad(u_k)^-1 Sigma_{a,k-1} Ad(u_k)^-T + S_k

(a perturbation ``T exp(xi) u = T u exp(Ad(u^-1) xi)``, ``Ad(u^-1) = Ad(u)^-1``; Barfoot &
Furgale 2014, sec. III, reduced to SE(2)), and for ``b < a`` the inverse
``T_{b,a}^-1`` with covariance ``Ad(T_{b,a}) Sigma Ad(T_{b,a})^T``.

``OdometryLog`` answers in O(1) with prefix sums: with the dead-reckoned poses ``P_k`` (from
``P_0 = I``), ``T_{a,b} = P_a^-1 P_b`` and, unrolling the recursion,
``Sigma_{a,b} = Ad(P_b^-1) (W_b - W_a) Ad(P_b^-1)^T`` with ``W_k = sum_{j <= k} Ad(P_j) S_j
Ad(P_j)^T`` (as ``Ad(P_j^-1 P_b)^-1 = Ad(P_b^-1) Ad(P_j)``). ``segment`` is the direct
composition, the reference the tests hold the log to.

Shapes: poses ``(x, y, theta)``, covariances 9 floats row-major (``contracts.se2``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from contracts.covariance import variance_problem
from contracts.se2 import (
    IDENTITY,
    Matrix3,
    Pose2,
    mat3_add,
    mat3_congruence,
    se2_adjoint,
    se2_compose,
    se2_inverse,
)

ZERO: Matrix3 = (0.0,) * 9

OdometryEntry = tuple[Pose2, Matrix3]
"""One keyframe increment and its covariance."""

MAX_COMMIT_ENTRIES = 64
"""Increments in one commitment at most (one transaction)."""


@dataclass(frozen=True, slots=True)
class OdometryCommitment:
    """``robot``'s increments of keyframes ``first_keyframe, first_keyframe + 1, ...``."""

    robot: int
    first_keyframe: int
    entries: tuple[OdometryEntry, ...]


def commitment_problem(
    commitment: OdometryCommitment,
    next_keyframe: int,
    floor: float,
    ceiling: float,
    max_condition: float,
) -> str | None:
    """Why ``commitment`` cannot extend a log whose next keyframe is ``next_keyframe``:
    ``gap`` / ``overlap``, ``empty`` / ``too_long``, a bad increment or covariance."""
    if not commitment.entries:
        return "empty"
    if len(commitment.entries) > MAX_COMMIT_ENTRIES:
        return "too_long"
    if commitment.first_keyframe > next_keyframe:
        return "gap"
    if commitment.first_keyframe < next_keyframe:
        return "overlap"
    for increment, covariance in commitment.entries:
        if len(increment) != 3 or not all(abs(v) < 1e6 for v in increment):
            return "bad_increment"
        problem = variance_problem(covariance, floor, ceiling, max_condition)
        if problem is not None:
            return f"covariance_{problem}"
    return None


def grow(t: Pose2, sigma: Matrix3, u: Pose2, s: Matrix3) -> tuple[Pose2, Matrix3]:
    """``(T u, Ad(u)^-1 Sigma Ad(u)^-T + S)``: one more increment on a segment."""
    return se2_compose(t, u), mat3_add(mat3_congruence(se2_adjoint(se2_inverse(u)), sigma), s)


def segment(
    entries: Sequence[OdometryEntry | None], a: int, b: int
) -> tuple[Pose2, Matrix3] | None:
    """Relative pose ``inv(P_a) P_b`` of keyframes ``a`` and ``b`` and its covariance (module
    docstring), from ``entries[k]`` = increment of keyframe ``k`` (``entries[0]`` unused);
    ``None`` when an increment is missing."""
    if a == b:
        return IDENTITY, ZERO
    lo, hi = (a, b) if a < b else (b, a)
    if lo < 0 or hi >= len(entries):
        return None
    t, sigma = IDENTITY, ZERO
    for k in range(lo + 1, hi + 1):
        entry = entries[k]
        if entry is None:
            return None
        t, sigma = grow(t, sigma, entry[0], entry[1])
    if a < b:
        return t, sigma
    return se2_inverse(t), mat3_congruence(se2_adjoint(t), sigma)


class OdometryLog:
    """One robot's committed increments with prefix poses and prefix covariance sums."""

    def __init__(self) -> None:
        self.entries: list[OdometryEntry] = []
        """``entries[k - 1]`` is keyframe ``k``'s increment."""
        self._poses: list[Pose2] = [IDENTITY]
        self._sums: list[Matrix3] = [ZERO]

    @property
    def next_keyframe(self) -> int:
        """The keyframe the next commitment must start at."""
        return len(self.entries) + 1

    def extend(self, entries: Sequence[OdometryEntry]) -> None:
        """Append increments (already checked by ``commitment_problem``)."""
        for increment, covariance in entries:
            pose = se2_compose(self._poses[-1], increment)
            self.entries.append((increment, covariance))
            self._poses.append(pose)
            self._sums.append(
                mat3_add(self._sums[-1], mat3_congruence(se2_adjoint(pose), covariance))
            )

    def pose(self, k: int) -> Pose2 | None:
        """Dead-reckoned pose of keyframe ``k``, or ``None`` if not committed yet."""
        return self._poses[k] if 0 <= k < len(self._poses) else None

    def segment(self, a: int, b: int) -> tuple[Pose2, Matrix3] | None:
        """``(inv(P_a) P_b, covariance)`` in O(1) (module docstring), ``None`` if uncommitted."""
        n = len(self._poses)
        if not (0 <= a < n and 0 <= b < n):
            return None
        if a == b:
            return IDENTITY, ZERO
        lo, hi = (a, b) if a < b else (b, a)
        p_hi = self._poses[hi]
        inv_hi = se2_inverse(p_hi)
        t = se2_compose(se2_inverse(self._poses[lo]), p_hi)
        diff = tuple(x - y for x, y in zip(self._sums[hi], self._sums[lo], strict=True))
        sigma = mat3_congruence(se2_adjoint(inv_hi), diff)  # type: ignore[arg-type]
        if a < b:
            return t, sigma
        return se2_inverse(t), mat3_congruence(se2_adjoint(t), sigma)

    def copy(self) -> OdometryLog:
        """An independent copy (the lists hold immutable tuples)."""
        other = OdometryLog()
        other.entries = list(self.entries)
        other._poses = list(self._poses)
        other._sums = list(self._sums)
        return other
