"""SE(2) geometry as small pure functions.

A pose or transform is a tuple ``(x, y, theta)``: translation in metres, rotation in radians,
theta wrapped to ``(-pi, pi]``. Composition follows the usual homogeneous-matrix convention
(Barfoot, *State Estimation for Robotics*, 2017, sec. 7.1; evo's ``lie_algebra``):

    compose(a, b) = a * b,   with  R(a*b) = R(a) R(b),  t(a*b) = t(a) + R(a) t(b).

A 3x3 covariance is a tuple of 9 floats, row-major, ordered (x, y, theta).
"""

from __future__ import annotations

import math

Pose2 = tuple[float, float, float]
Matrix3 = tuple[float, float, float, float, float, float, float, float, float]

IDENTITY: Pose2 = (0.0, 0.0, 0.0)


def wrap_angle(theta: float) -> float:
    """Wrap an angle to ``(-pi, pi]``."""
    wrapped = math.remainder(theta, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def se2_compose(a: Pose2, b: Pose2) -> Pose2:
    """Return ``a * b``: first ``a``, then ``b`` expressed in ``a``'s frame."""
    ax, ay, at = a
    bx, by, bt = b
    c, s = math.cos(at), math.sin(at)
    return (ax + c * bx - s * by, ay + s * bx + c * by, wrap_angle(at + bt))


def se2_inverse(a: Pose2) -> Pose2:
    """Return ``a^-1`` so that ``se2_compose(a, se2_inverse(a)) == IDENTITY``."""
    ax, ay, at = a
    c, s = math.cos(at), math.sin(at)
    return (-c * ax - s * ay, s * ax - c * ay, wrap_angle(-at))


def se2_between(a: Pose2, b: Pose2) -> Pose2:
    """Return ``a^-1 * b``: the pose of ``b`` expressed in the frame of ``a``.

    This is a loop closure's ``transform``: ``T = inv(P_sender) * P_receiver``.
    """
    return se2_compose(se2_inverse(a), b)


def se2_exp(twist: Pose2) -> Pose2:
    """The pose reached by the constant twist ``(vx, vy, w)`` in unit time.

    ``t = V(w) v`` with ``V = [[sin w / w, -(1 - cos w) / w], [(1 - cos w) / w, sin w / w]]``
    (Sola et al., "A micro Lie theory", 2018, eq. 156); ``V = I`` for ``w -> 0``.
    """
    vx, vy, w = twist
    if abs(w) < 1e-9:
        a, b = 1.0 - w * w / 6.0, w / 2.0
    else:
        a, b = math.sin(w) / w, (1.0 - math.cos(w)) / w
    return (a * vx - b * vy, b * vx + a * vy, wrap_angle(w))


def se2_log(pose: Pose2) -> Pose2:
    """The twist ``(vx, vy, w)`` with ``se2_exp(twist) == pose`` and ``w`` in ``(-pi, pi]``."""
    x, y, w = pose
    w = wrap_angle(w)
    if abs(w) < 1e-9:
        a, b = 1.0 - w * w / 6.0, w / 2.0
    else:
        a, b = math.sin(w) / w, (1.0 - math.cos(w)) / w
    det = a * a + b * b  # V^-1 = [[a, b], [-b, a]] / det
    return ((a * x + b * y) / det, (-b * x + a * y) / det, w)


def cycle_residual(t_ij: Pose2, t_jk: Pose2, t_ki: Pose2) -> Pose2:
    """Residual ``T_ij * T_jk * T_ki`` of a directed 3-cycle; the identity when consistent."""
    return se2_compose(se2_compose(t_ij, t_jk), t_ki)


def se2_adjoint(t: Pose2) -> Matrix3:
    """Adjoint of ``t`` acting on (x, y, theta) tangent vectors, row-major.

    ``Ad(T) = [[R, J t], [0, 1]]`` with ``J = [[0, 1], [-1, 0]]`` for the (x, y, theta) ordering
    used by GTSAM's ``Pose2.AdjointMap`` (Sola et al., "A micro Lie theory", 2018, eq. 163).
    """
    x, y, theta = t
    c, s = math.cos(theta), math.sin(theta)
    return (c, -s, y, s, c, -x, 0.0, 0.0, 1.0)


def mat3_mul(a: Matrix3, b: Matrix3) -> Matrix3:
    """Return the 3x3 product ``a @ b``."""
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6],
        a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
        a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6],
        a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8],
    )


def mat3_transpose(a: Matrix3) -> Matrix3:
    """Return ``a^T``."""
    return (a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8])


def mat3_add(a: Matrix3, b: Matrix3) -> Matrix3:
    """Return ``a + b``."""
    return (
        a[0] + b[0],
        a[1] + b[1],
        a[2] + b[2],
        a[3] + b[3],
        a[4] + b[4],
        a[5] + b[5],
        a[6] + b[6],
        a[7] + b[7],
        a[8] + b[8],
    )


def mat3_congruence(a: Matrix3, sigma: Matrix3) -> Matrix3:
    """Return ``a @ sigma @ a^T`` (covariance transported by a linear map)."""
    return mat3_mul(mat3_mul(a, sigma), mat3_transpose(a))


def mat3_solve(a: Matrix3, v: Pose2) -> Pose2 | None:
    """Solve ``a @ x = v`` by Cramer's rule; ``None`` when ``a`` is (numerically) singular."""
    det = (
        a[0] * (a[4] * a[8] - a[5] * a[7])
        - a[1] * (a[3] * a[8] - a[5] * a[6])
        + a[2] * (a[3] * a[7] - a[4] * a[6])
    )
    if not math.isfinite(det) or abs(det) < 1e-300:
        return None
    x0, x1, x2 = v
    d0 = (
        x0 * (a[4] * a[8] - a[5] * a[7])
        - a[1] * (x1 * a[8] - a[5] * x2)
        + a[2] * (x1 * a[7] - a[4] * x2)
    )
    d1 = (
        a[0] * (x1 * a[8] - a[5] * x2)
        - x0 * (a[3] * a[8] - a[5] * a[6])
        + a[2] * (a[3] * x2 - x1 * a[6])
    )
    d2 = (
        a[0] * (a[4] * x2 - x1 * a[7])
        - a[1] * (a[3] * x2 - x1 * a[6])
        + x0 * (a[3] * a[7] - a[4] * a[6])
    )
    return (d0 / det, d1 / det, d2 / det)


def cycle_covariance(
    t_ij: Pose2, t_jk: Pose2, sigma_ij: Matrix3, sigma_jk: Matrix3, sigma_ki: Matrix3
) -> Matrix3:
    """First-order covariance of ``cycle_residual(t_ij, t_jk, t_ki)`` near the identity.

    Covariances are body-frame (right-perturbation, ``T_e = T exp(xi)``), GTSAM's convention
    for a ``BetweenFactor``. Moving every perturbation to the right of the product,
    ``xi_R = Ad(T_jk T_ki)^-1 xi_ij + Ad(T_ki)^-1 xi_jk + xi_ki``; on a consistent cycle
    ``(T_jk T_ki)^-1 = T_ij`` and ``T_ki^-1 = T_ij T_jk``, hence

        Sigma_R = Ad(T_ij) S_ij Ad(T_ij)^T + Ad(T_ij T_jk) S_jk Ad(T_ij T_jk)^T + S_ki

    (Barfoot & Furgale, "Associating uncertainty with three-dimensional poses for use in
    estimation problems", IEEE T-RO 2014, sec. III, reduced to SE(2)).
    """
    ad_ij = se2_adjoint(t_ij)
    ad_ijk = se2_adjoint(se2_compose(t_ij, t_jk))
    return mat3_add(
        mat3_add(mat3_congruence(ad_ij, sigma_ij), mat3_congruence(ad_ijk, sigma_jk)), sigma_ki
    )


def mahalanobis_squared(residual: Pose2, sigma: Matrix3) -> float | None:
    """Return ``r^T Sigma^-1 r``; ``None`` when ``sigma`` is singular."""
    solved = mat3_solve(sigma, residual)
    if solved is None:
        return None
    return residual[0] * solved[0] + residual[1] * solved[1] + residual[2] * solved[2]
