"""Signed odometry and cycles through it: loop closures that share no keyframe validate."""

import math

import numpy as np
import pytest

from contracts import ContractParams, LoopClosureContract, LoopClosureProposal
from contracts.cycles import cycle_gate, cycle_residual_covariance, inverse_piece
from contracts.odometry import OdometryCommitment, OdometryLog, segment
from contracts.se2 import se2_between, se2_compose
from tests.contracts.builders import NOISE_COVARIANCE

ODOMETRY = ContractParams(odometry_cycles=True)
"""Cycles through odometry are opt-in."""
ODOM_COV = (4e-6, 0.0, 0.0, 0.0, 4e-6, 0.0, 0.0, 0.0, 2e-5)


def trajectories(rng, robots, n=40):
    """True poses of each robot (a noisy random walk near the origin) and its committed
    odometry (the true increments with odometry noise drawn from ``ODOM_COV``)."""
    truth, odometry = {}, {}
    for r in robots:
        pose = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi))
        poses, entries = [pose], []
        for _ in range(n):
            step = (0.5, 0.0, rng.normal(0, 0.3))
            pose = se2_compose(pose, step)
            poses.append(pose)
            noise = (
                rng.normal(0, 2e-3),
                rng.normal(0, 2e-3),
                rng.normal(0, math.sqrt(2e-5)),
            )
            entries.append((se2_compose(step, noise), ODOM_COV))
        truth[r], odometry[r] = poses, entries
    return truth, odometry


def closure(truth, rng, s, ks, r, kr, offset=(0.0, 0.0), scene="x"):
    t = se2_between(truth[s][ks], truth[r][kr])
    noise = (rng.normal(0, 0.05), rng.normal(0, 0.05), rng.normal(0, 0.01))
    dx, dy, dt = se2_compose(t, noise)
    return LoopClosureProposal(
        f"{scene}{s}{ks}{r}{kr}",
        s,
        ks,
        r,
        kr,
        (dx + offset[0], dy + offset[1], dt),
        NOISE_COVARIANCE,
    )


def contract_with_odometry(params, odometry, robots=range(8)):
    c = LoopClosureContract(params, robots)
    for r, entries in odometry.items():
        for first in range(0, len(entries), 32):
            assert (
                c.commit_odometry(
                    OdometryCommitment(r, first + 1, tuple(entries[first : first + 32]))
                )
                is None
            )
    return c


def test_segments_grow_covariance_as_direct_composition():
    rng = np.random.default_rng(1)
    _, odometry = trajectories(rng, [0])
    log = OdometryLog()
    log.extend(odometry[0])
    entries = [None, *odometry[0]]
    for a, b in [(0, 40), (3, 17), (17, 3), (9, 9), (39, 40)]:
        t1, s1 = segment(entries, a, b)
        t2, s2 = log.segment(a, b)
        assert np.allclose(t1, t2, atol=1e-12) and np.allclose(s1, s2, atol=1e-15)
    assert log.segment(0, 41) is None
    # grown: the variance of a longer segment is larger
    assert log.segment(0, 40)[1][0] > log.segment(0, 10)[1][0] > log.segment(0, 1)[1][0]


def test_cycle_covariance_matches_monte_carlo():
    rng = np.random.default_rng(2)
    pieces = [((1.0, 0.5, 0.3), NOISE_COVARIANCE), ((2.0, -1.0, -0.2), ODOM_COV)]
    total = se2_compose(pieces[0][0], pieces[1][0])
    pieces.append(inverse_piece(total, NOISE_COVARIANCE))
    residual, sigma = cycle_residual_covariance(pieces)
    assert np.allclose(residual, 0.0, atol=1e-12)
    samples = []
    noise = [
        rng.multivariate_normal(np.zeros(3), np.array(s).reshape(3, 3), 8000) for _, s in pieces
    ]
    for n in range(8000):
        product = (0.0, 0.0, 0.0)
        for (t, _), xi in zip(pieces, noise, strict=True):
            product = se2_compose(product, se2_compose(t, tuple(xi[n])))
        samples.append(product)
    empirical = np.cov(np.array(samples).T)
    model = np.array(sigma).reshape(3, 3)
    assert np.allclose(np.diag(empirical), np.diag(model), rtol=0.06)
    assert np.allclose(empirical, model, atol=1.5e-4)
    assert cycle_gate(pieces, 21.1, 0.15) is True
    assert cycle_gate(pieces, 21.1, 0.01) is None  # not informative


def test_closures_that_share_no_keyframe_validate_through_odometry():
    rng = np.random.default_rng(3)
    truth, odometry = trajectories(rng, [0, 1, 2])
    stream = [
        closure(truth, rng, 0, 5, 1, 7),
        closure(truth, rng, 1, 9, 2, 3),
        closure(truth, rng, 2, 6, 0, 8),
    ]
    thesis = LoopClosureContract(ContractParams.thesis(), range(8))
    for p in stream:
        thesis.propose(p)
    assert thesis.validated_indices() == []
    c = contract_with_odometry(ODOMETRY, odometry)
    for p in stream:
        c.propose(p)
    assert c.validated_indices() == [0, 1, 2]
    assert c.triangles == [(0, 1, 2)]
    assert [r.security_level for r in c.records] == [1, 1, 1]


@pytest.mark.parametrize("offset", [(9.0, 9.0), (1.0, -0.6)])
def test_a_wrong_closure_fails_the_odometry_triangle(offset):
    rng = np.random.default_rng(4)
    truth, odometry = trajectories(rng, [0, 1, 2])
    stream = [
        closure(truth, rng, 0, 5, 1, 7),
        closure(truth, rng, 1, 9, 2, 3, offset=offset),
        closure(truth, rng, 2, 6, 0, 8),
    ]
    c = contract_with_odometry(ODOMETRY, odometry)
    for p in stream:
        c.propose(p)
    assert c.validated_indices() == [] and c.triangles == []
    assert [x.kind for x in c.evidence.contradictions] == ["triangle"]


def test_pairwise_consistency_disputes_a_liar_behind_any_front_end():
    """Robot 1 measures robot 0 wrongly; robot 0's closures of robot 1 at other keyframes
    contradict it through both odometries (PCM), with no mutual pair and no scene."""
    rng = np.random.default_rng(5)
    truth, odometry = trajectories(rng, [0, 1])
    c = contract_with_odometry(ODOMETRY, odometry)
    c.propose(closure(truth, rng, 0, 5, 1, 7))
    c.propose(closure(truth, rng, 0, 12, 1, 15))
    c.propose(closure(truth, rng, 1, 9, 0, 6, offset=(3.0, 0.0)))
    c.propose(closure(truth, rng, 1, 20, 0, 18))
    assert c.records[2].disputed and not c.records[3].disputed
    passed, failed = c.evidence.pair_tally[(0, 1)]
    assert failed == 2 and passed >= 1  # one pair of the honest closure is not informative


def test_commitments_must_be_contiguous_and_sane():
    c = LoopClosureContract(ODOMETRY, range(3))
    entry = ((0.5, 0.0, 0.0), ODOM_COV)
    assert c.commit_odometry(OdometryCommitment(1, 2, (entry,))) == "gap"
    assert c.commit_odometry(OdometryCommitment(1, 1, (entry, entry))) is None
    assert c.commit_odometry(OdometryCommitment(1, 2, (entry,))) == "overlap"
    tiny = ((0.5, 0.0, 0.0), (1e-100, 0, 0, 0, 1e-100, 0, 0, 0, 1e-100))
    assert c.commit_odometry(OdometryCommitment(1, 3, (tiny,))) == "covariance_below_floor"
    assert c.commit_odometry(OdometryCommitment(9, 1, (entry,))) == "unknown_robot"
    before = c.state_digest()
    assert c.commit_odometry(OdometryCommitment(1, 3, (entry,))) is None
    assert c.state_digest() != before
    assert c.odometry[1].next_keyframe == 4
