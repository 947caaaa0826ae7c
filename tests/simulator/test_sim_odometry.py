"""Thrun's sampling odometry model (Probabilistic Robotics, table 5.6): statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contracts.se2 import Pose2, se2_between, wrap_angle
from simulator.odometry import (
    compose_increment,
    decompose,
    increment_covariance,
    motion_variances,
    right_perturbation_covariance,
    sample_odometry,
)

ALPHAS = (2e-3, 1e-3, 5e-4, 1e-4)


@pytest.mark.parametrize(
    "u", [(0.5, 0.0, 0.0), (0.4, 0.1, 0.3), (0.0, 0.0, 0.5), (0.3, -0.2, -1.0)]
)
def test_decompose_round_trip(u: Pose2) -> None:
    back = compose_increment(*decompose(u))
    assert all(math.isclose(a, b, abs_tol=1e-12) for a, b in zip(back, u, strict=True))


def test_zero_alphas_are_noiseless() -> None:
    rng = np.random.default_rng(0)
    noisy, cov = sample_odometry((0.4, 0.1, 0.3), (0.0, 0.0, 0.0, 0.0), rng)
    assert all(
        math.isclose(a, b, abs_tol=1e-12) for a, b in zip(noisy, (0.4, 0.1, 0.3), strict=True)
    )
    assert max(cov) < 1e-8


@pytest.mark.parametrize("u", [(0.5, 0.0, 0.0), (0.45, 0.1, 0.4), (0.0, 0.0, 0.5)])
def test_sample_statistics_match_table_5_6(u: Pose2) -> None:
    rng = np.random.default_rng(42)
    n = 20000
    samples = np.array([sample_odometry(u, ALPHAS, rng)[0] for _ in range(n)])
    # Noise on (rot1, trans, rot2) has the variances of table 5.6 ...
    parts = np.array([decompose(tuple(s)) for s in samples])
    rot1, trans, rot2 = decompose(u)
    if trans > 0:
        expected = motion_variances(rot1, trans, rot2, ALPHAS)
        measured = np.var(parts, axis=0)
        assert np.allclose(measured, expected, rtol=0.06)
        assert np.allclose(np.mean(parts, axis=0), (rot1, trans, rot2), atol=4e-3)
    # ... and the increment's sample covariance matches the first-order covariance.
    sample_cov = np.cov(samples.T)
    model = np.array(increment_covariance(rot1, trans, rot2, ALPHAS)).reshape(3, 3)
    scale = np.sqrt(np.outer(np.diag(model), np.diag(model)))
    assert np.all(np.abs(sample_cov - model) <= 0.08 * scale + 1e-9)
    assert np.allclose(np.mean(samples, axis=0), u, atol=5e-3)


def test_covariance_is_symmetric_positive_definite() -> None:
    cov = np.array(increment_covariance(0.3, 0.5, -0.2, ALPHAS)).reshape(3, 3)
    assert np.allclose(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_sampling_is_seeded() -> None:
    a = [sample_odometry((0.5, 0.0, 0.1), ALPHAS, np.random.default_rng(3)) for _ in range(2)]
    assert a[0] == a[1]


@pytest.mark.parametrize(
    "u", [(0.5, 0.0, 0.0), (0.45, 0.1, 0.4), (0.0, 0.0, 0.5), (0.0, 0.0, -0.5)]
)
def test_covariance_whitens_the_right_perturbation(u: Pose2) -> None:
    # GTSAM / g2o convention: the error of a reading z is xi = Log(inv(z) u) ~ inv(z) u; the
    # returned covariance must whiten it (mean squared Mahalanobis norm <= 3, the number of
    # noisy directions), also for turns in place, where the start-frame covariance does not.
    rng = np.random.default_rng(7)
    d2 = []
    for _ in range(4000):
        z, cov = sample_odometry(u, ALPHAS, rng)
        ex, ey, et = se2_between(z, u)
        e = np.array([ex, ey, wrap_angle(et)])
        d2.append(float(e @ np.linalg.solve(np.array(cov).reshape(3, 3), e)))
    assert 1.5 < float(np.mean(d2)) < 3.3


def test_right_perturbation_covariance_is_a_rotation() -> None:
    sigma = np.array([[4.0, 0.5, 0.1], [0.5, 1.0, 0.2], [0.1, 0.2, 0.3]]) * 1e-4
    theta = 0.7
    c, s = math.cos(theta), math.sin(theta)
    a = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    flat = tuple(float(v) for v in sigma.reshape(-1))
    out = right_perturbation_covariance((0.1, 0.2, theta), flat)  # type: ignore[arg-type]
    assert np.allclose(np.array(out).reshape(3, 3), a @ sigma @ a.T, atol=1e-15)
