"""Thrun's sampling odometry motion model and its first-order covariance.

Model (Thrun, Burgard, Fox, *Probabilistic Robotics*, 2005, table 5.6,
``sample_motion_model_odometry``): a relative motion ``u = (dx, dy, dtheta)`` in the body frame
of the previous pose is decomposed into

    rot1 = atan2(dy, dx),  trans = sqrt(dx^2 + dy^2),  rot2 = dtheta - rot1

(``rot1 = 0`` for a turn in place, ``trans < 1e-9``) and perturbed with zero-mean Gaussians

    rot1_hat  = rot1  - N(a1 rot1^2 + a2 trans^2)
    trans_hat = trans - N(a3 trans^2 + a4 (rot1^2 + rot2^2))
    rot2_hat  = rot2  - N(a1 rot2^2 + a2 trans^2)

(``N(var)`` a sample of variance ``var``; the book writes ``rot1_hat = rot1 - sample(...)``),
giving the noisy increment ``(trans_hat cos rot1_hat, trans_hat sin rot1_hat,
rot1_hat + rot2_hat)``. The simulator applies the model once per keyframe increment (the
"odometry reading" between consecutive keyframes, ~0.5 m or ~0.5 rad), so the alphas are per
keyframe. Units: a1 (rad^2/rad^2), a2 (rad^2/m^2), a3 (m^2/m^2), a4 (m^2/rad^2).

Covariance: linearising ``g(rot1, trans, rot2) = (trans cos rot1, trans sin rot1, rot1 + rot2)``
at the measured values, ``Sigma = J diag(v_rot1, v_trans, v_rot2) J^T`` with

    J = [[-trans sin rot1, cos rot1, 0],
         [ trans cos rot1, sin rot1, 0],
         [ 1,              0,        1]]

plus ``floor`` on the diagonal so it stays positive definite (``increment_covariance``). That is
the covariance of the *additive* error of ``(dx, dy, dtheta)`` in the frame of the increment's
START pose. The stream and the back end use the project's convention instead (``contracts.se2``,
GTSAM's ``BetweenFactorPose2``, g2o): the covariance of the right perturbation ``xi`` with
``u = z exp(xi)``, i.e. in the frame of the increment's END pose. With ``z = u + e`` additively,
``inv(z) u = (-R(-dtheta_z) e_xy, -e_theta)`` exactly, so ``sample_odometry`` returns
``A Sigma A^T`` with ``A = diag(R(-dtheta_z), 1)`` (``right_perturbation_covariance``). Without
it, a 0.5 rad turn in place (rot1 = 0: no lateral noise at the start frame) claimed a lateral
std of 3e-5 m in the end frame against a real ~4e-4 m (mean whitened chi2 ~80 instead of 3).

Calibration (``bftslam calibrate``, docs/simulator.md): alphas of the fixed shape
``k * (1, 1, 1/3, 1/12)``; ``k`` bisected (in log) so that the thesis scenario's 8-robot dead
reckoning (each robot anchored at its true initial pose, one joint SE(2) Umeyama alignment of
all keyframes of all robots, no scale) has a mean APE translation RMSE over seeds 0-7 equal to
the thesis's 0.867 m over 2400 s: ``k = 3.839e-05``, defaults ``(3.84e-05, 3.84e-05,
1.28e-05, 3.2e-06)``. Measured RMSE per seed 0..7: 0.940, 1.007, 1.061, 0.915, 0.671, 0.908,
0.717, 0.717 m (mean 0.867 m, ``simulator.calibrate.CALIBRATION_RESULTS``). Per 0.5 m keyframe
this is a heading std of ~0.0044 rad and a translation std of ~1.8 mm. The thesis's
alphas (150, 160, 1, 0.001) are in its own per-message units and are not reused.
"""

from __future__ import annotations

import math

import numpy as np

from contracts.se2 import Matrix3, Pose2, wrap_angle

Alphas = tuple[float, float, float, float]

COVARIANCE_FLOOR = 1e-9
ZERO_COVARIANCE: Matrix3 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def decompose(u: Pose2) -> tuple[float, float, float]:
    """Return ``(rot1, trans, rot2)`` of a body-frame increment ``u = (dx, dy, dtheta)``."""
    dx, dy, dtheta = u
    trans = math.hypot(dx, dy)
    rot1 = math.atan2(dy, dx) if trans >= 1e-9 else 0.0
    return rot1, trans, wrap_angle(dtheta - rot1)


def compose_increment(rot1: float, trans: float, rot2: float) -> Pose2:
    """Return the body-frame increment of ``rot1``, then ``trans``, then ``rot2``."""
    return (trans * math.cos(rot1), trans * math.sin(rot1), wrap_angle(rot1 + rot2))


def motion_variances(rot1: float, trans: float, rot2: float, alphas: Alphas) -> Pose2:
    """Variances ``(v_rot1, v_trans, v_rot2)`` of Thrun's table 5.6 for one increment."""
    a1, a2, a3, a4 = alphas
    return (
        a1 * rot1 * rot1 + a2 * trans * trans,
        a3 * trans * trans + a4 * (rot1 * rot1 + rot2 * rot2),
        a1 * rot2 * rot2 + a2 * trans * trans,
    )


def increment_covariance(
    rot1: float, trans: float, rot2: float, alphas: Alphas, floor: float = COVARIANCE_FLOOR
) -> Matrix3:
    """First-order body-frame covariance of the increment ``g(rot1, trans, rot2)`` (see module)."""
    v1, vt, v2 = motion_variances(rot1, trans, rot2, alphas)
    c, s = math.cos(rot1), math.sin(rot1)
    # J = [[-trans s, c, 0], [trans c, s, 0], [1, 0, 1]]; Sigma = J diag(v1, vt, v2) J^T.
    sxx = trans * trans * s * s * v1 + c * c * vt + floor
    syy = trans * trans * c * c * v1 + s * s * vt + floor
    sxy = -trans * trans * s * c * v1 + s * c * vt
    sxt = -trans * s * v1
    syt = trans * c * v1
    stt = v1 + v2 + floor
    return (sxx, sxy, sxt, sxy, syy, syt, sxt, syt, stt)


def right_perturbation_covariance(increment: Pose2, covariance: Matrix3) -> Matrix3:
    """Turn the additive start-frame covariance of ``increment`` into the right-perturbation one.

    ``A Sigma A^T`` with ``A = [[c, s, 0], [-s, c, 0], [0, 0, 1]]``, ``c, s`` the cosine and sine
    of ``increment``'s rotation (see the module docstring); symmetric by construction.
    """
    c, s = math.cos(increment[2]), math.sin(increment[2])
    a00, a01, a02, _, a11, a12, _, _, a22 = covariance
    # rows of A Sigma: r0 = c * row0 + s * row1, r1 = -s * row0 + c * row1, r2 = row2
    m00 = c * a00 + s * a01
    m01 = c * a01 + s * a11
    m02 = c * a02 + s * a12
    m10 = -s * a00 + c * a01
    m11 = -s * a01 + c * a11
    m12 = -s * a02 + c * a12
    xx = m00 * c + m01 * s
    xy = -m00 * s + m01 * c
    yy = -m10 * s + m11 * c
    return (xx, xy, m02, xy, yy, m12, m02, m12, a22)


def sample_odometry(u: Pose2, alphas: Alphas, rng: np.random.Generator) -> tuple[Pose2, Matrix3]:
    """Sample a noisy reading of the true body-frame increment ``u`` (Thrun table 5.6).

    Returns ``(noisy increment (dx, dy, dtheta), its 3x3 covariance)``; the covariance is
    evaluated at the noisy reading, as a robot would (it never sees the true motion), and given
    in the right-perturbation convention (``right_perturbation_covariance``). Draws
    exactly three standard normals from ``rng``. ``trans_hat`` may come out negative (a small
    backward motion), as in the book.
    """
    rot1, trans, rot2 = decompose(u)
    v1, vt, v2 = motion_variances(rot1, trans, rot2, alphas)
    n1, nt, n2 = rng.standard_normal(3)
    rot1_hat = rot1 - math.sqrt(v1) * float(n1)
    trans_hat = trans - math.sqrt(vt) * float(nt)
    rot2_hat = rot2 - math.sqrt(v2) * float(n2)
    noisy = compose_increment(rot1_hat, trans_hat, rot2_hat)
    additive = increment_covariance(rot1_hat, trans_hat, rot2_hat, alphas)
    return noisy, right_perturbation_covariance(noisy, additive)
