"""Geometry identities of contracts.se2."""

import math

from hypothesis import given
from hypothesis import strategies as st

from contracts.se2 import (
    IDENTITY,
    cycle_covariance,
    cycle_residual,
    mahalanobis_squared,
    se2_between,
    se2_compose,
    se2_exp,
    se2_inverse,
    se2_log,
    wrap_angle,
)

coord = st.floats(-50, 50, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)
pose = st.tuples(coord, coord, angle)


def close(a, b, tol=1e-9):
    return abs(a[0] - b[0]) < tol and abs(a[1] - b[1]) < tol and abs(wrap_angle(a[2] - b[2])) < tol


@given(angle)
def test_wrap_angle_range(theta):
    wrapped = wrap_angle(theta)
    assert -math.pi < wrapped <= math.pi
    assert abs(math.sin(wrapped) - math.sin(theta)) < 1e-9
    assert abs(math.cos(wrapped) - math.cos(theta)) < 1e-9


@given(pose)
def test_inverse_composes_to_identity(a):
    assert close(se2_compose(a, se2_inverse(a)), IDENTITY)
    assert close(se2_compose(se2_inverse(a), a), IDENTITY)


@given(pose, pose, pose)
def test_composition_is_associative(a, b, c):
    assert close(se2_compose(se2_compose(a, b), c), se2_compose(a, se2_compose(b, c)), 1e-7)


@given(pose, pose)
def test_between_recovers_receiver(a, b):
    assert close(se2_compose(a, se2_between(a, b)), b, 1e-7)


@given(pose, pose, pose)
def test_consistent_cycle_has_identity_residual(pi, pj, pk):
    residual = cycle_residual(se2_between(pi, pj), se2_between(pj, pk), se2_between(pk, pi))
    assert close(residual, IDENTITY, 1e-7)


def test_known_composition():
    # Quarter turn then one metre forward ends at (0, 1) facing +y.
    assert close(se2_compose((0.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0)), (0.0, 1.0, math.pi / 2))


def test_cycle_covariance_matches_monte_carlo():
    import numpy as np

    rng = np.random.default_rng(3)
    t1, t2 = (2.0, 1.0, 0.7), (-1.0, 3.0, -0.4)
    t3 = se2_inverse(se2_compose(t1, t2))
    sigma = (0.04**2, 0, 0, 0, 0.03**2, 0, 0, 0, 0.02**2)

    def perturb(t):
        xi = rng.normal(0, [0.04, 0.03, 0.02])
        return se2_compose(t, (float(xi[0]), float(xi[1]), float(xi[2])))

    samples = np.array(
        [cycle_residual(perturb(t1), perturb(t2), perturb(t3)) for _ in range(20000)]
    )
    empirical = np.cov(samples.T)
    predicted = np.array(cycle_covariance(t1, t2, sigma, sigma, sigma)).reshape(3, 3)
    assert np.allclose(empirical, predicted, rtol=0.1, atol=2e-5)


def test_mahalanobis_of_unit_covariance_is_squared_norm():
    assert abs(mahalanobis_squared((1.0, 2.0, 3.0), (1, 0, 0, 0, 1, 0, 0, 0, 1)) - 14.0) < 1e-12
    assert mahalanobis_squared((1.0, 0.0, 0.0), (0, 0, 0, 0, 0, 0, 0, 0, 0)) is None


@given(pose)
def test_log_inverts_exp(a):
    assert close(se2_exp(se2_log(a)), a, 1e-7)


@given(pose, st.integers(1, 40))
def test_equal_steps_of_the_log_compose_to_the_pose(a, steps):
    vx, vy, w = se2_log(a)
    step = se2_exp((vx / steps, vy / steps, w / steps))
    out = IDENTITY
    for _ in range(steps):
        out = se2_compose(out, step)
    assert close(out, a, 1e-6)


def test_exp_of_a_pure_turn_and_a_quarter_arc():
    assert close(se2_exp((0.0, 0.0, 1.0)), (0.0, 0.0, 1.0))
    # A quarter circle of radius 1 (speed pi/2, turn pi/2) ends at (1, 1) facing +y.
    assert close(se2_exp((math.pi / 2, 0.0, math.pi / 2)), (1.0, 1.0, math.pi / 2))
