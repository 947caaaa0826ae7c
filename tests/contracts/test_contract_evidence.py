"""Covariance sanity and negative evidence: disputes, chance triangles, flags, no honest victim."""

import numpy as np
import pytest

from contracts import (
    ContractParams,
    LoopClosureContract,
    LoopClosureProposal,
    RefusalReason,
    Status,
    elect_sender,
)
from contracts.covariance import covariance_problem, variance_problem
from contracts.se2 import se2_between, se2_compose, se2_inverse
from node.attacks import Collude
from tests.contracts.builders import NOISE_COVARIANCE, measure, scene_poses

ROBOTS = list(range(8))
INDEFINITE_POSITIVE_DET = (0.0025, 0.005, 0.001, 0.005, 0.0025, 0.001, 0.001, 0.001, 1e-4)
"""Correlations all 2 (eigenvalues of the correlation matrix 5, -1, -1): determinant > 0."""


def with_cov(p: LoopClosureProposal, cov) -> LoopClosureProposal:
    return LoopClosureProposal(
        p.scene, p.sender, p.sender_keyframe, p.receiver, p.receiver_keyframe, p.transform, cov
    )


@pytest.mark.parametrize(
    ("cov", "problem"),
    [
        (NOISE_COVARIANCE, None),
        ((100.0, 0, 0, 0, 100.0, 0, 0, 0, 100.0), "above_ceiling"),
        ((1e-100, 0, 0, 0, 1e-100, 0, 0, 0, 1e-100), "below_floor"),
        # indefinite, positive diagonal: one and two negative eigenvalues (det < 0, det > 0)
        ((0.0025, 0.005, 0.0, 0.005, 0.0025, 0.0, 0.0, 0.0, 1e-4), "not_positive_definite"),
        (INDEFINITE_POSITIVE_DET, "not_positive_definite"),
        # correlation 0.99995: positive definite, condition number ~ 4e4
        ((0.0025, 0.00249987, 0, 0.00249987, 0.0025, 0, 0, 0, 1e-4), "ill_conditioned"),
        ((0.0025, 0.001, 0, 0.002, 0.0025, 0, 0, 0, 1e-4), "not_symmetric"),
    ],
)
def test_covariance_sanity(cov, problem):
    assert covariance_problem(cov, 0.05, 0.01, 10.0, 1e4) == problem
    if problem in ("not_positive_definite", "ill_conditioned", None):
        assert (np.linalg.eigvalsh(np.array(cov).reshape(3, 3)).min() > 0) == (
            problem != "not_positive_definite"
        )


def test_indefinite_with_positive_determinant_is_refused_by_the_contract():
    cov = INDEFINITE_POSITIVE_DET
    m = np.array(cov).reshape(3, 3)
    assert np.linalg.det(m) > 0 and np.linalg.eigvalsh(m).min() < 0
    poses = scene_poses(np.random.default_rng(1), [1, 2, 3])
    for params in (ContractParams(), ContractParams.thesis()):
        c = LoopClosureContract(params, ROBOTS)
        outcome = c.propose(with_cov(measure(None, "s", 1, 2, poses), cov))
        assert outcome.reason is RefusalReason.BAD_COVARIANCE
        assert c.balances[1] == 100


def test_a_wide_covariance_is_refused_and_changes_nothing():
    poses = scene_poses(np.random.default_rng(1), [1, 2, 3])
    c = LoopClosureContract(ContractParams(), ROBOTS)
    before = c.state_digest()
    wide = with_cov(
        measure(None, "s", 1, 2, poses, offset=(0.4, 0.0)), (100.0, 0, 0, 0, 100.0, 0, 0, 0, 100.0)
    )
    assert c.propose(wide).reason is RefusalReason.BAD_COVARIANCE
    assert c.balances == LoopClosureContract(ContractParams(), ROBOTS).balances
    assert c.state_digest() != before  # the refusal is on the books
    # The thesis's rules keep only positive definiteness: the wide one is accepted there.
    t = LoopClosureContract(ContractParams.thesis(), ROBOTS)
    assert t.propose(wide).status is Status.PENDING


def test_odometry_variance_bounds():
    honest = (3.2e-6, 0.0, 0.0, 0.0, 2.4e-6, 1e-6, 0.0, 1e-6, 1.9e-5)
    assert variance_problem(honest, 1e-12, 1.0, 1e8) is None
    assert variance_problem((1e-100, *honest[1:]), 1e-12, 1.0, 1e8) == "below_floor"


def chance_triangle(poses):
    """B1 (6) and B2 (7) offset their edges so that the triangle 6 -> 7 -> 0 -> 6 closes."""
    t1 = se2_between(poses[6], poses[7])
    t2 = se2_between(poses[7], poses[0])
    t3 = se2_between(poses[0], poses[6])
    bad1 = (t1[0] + 9.0, t1[1] + 9.0, t1[2])
    bad2 = se2_compose(se2_inverse(bad1), se2_inverse(t3))  # bad1 * bad2 * t3 = I
    assert abs(bad2[0] - t2[0]) + abs(bad2[1] - t2[1]) > 5.0
    return [
        LoopClosureProposal("s", 6, 60, 7, 70, bad1, NOISE_COVARIANCE),
        LoopClosureProposal("s", 7, 70, 0, 0, bad2, NOISE_COVARIANCE),
        LoopClosureProposal("s", 0, 0, 6, 60, t3, NOISE_COVARIANCE),
    ]


def test_a_chance_triangle_does_not_validate_once_an_honest_mutual_pair_disputes_it():
    poses = scene_poses(np.random.default_rng(2), ROBOTS)
    kf = {r: 10 * r for r in ROBOTS}
    triangle = chance_triangle(poses)
    honest_reverse = measure(None, "s", 0, 7, poses, keyframe_of=kf)  # 0 -> 7, true
    # The thesis's rules validate the chance triangle.
    t = LoopClosureContract(ContractParams.thesis(), ROBOTS)
    for p in [*triangle, honest_reverse]:
        t.propose(p)
    assert [r.status for r in t.records[:3]] == [Status.VALIDATED] * 3
    # With negative evidence: the honest reverse of 7 -> 0 disputes it, before or after.
    for order in ([honest_reverse, *triangle], [*triangle, honest_reverse]):
        c = LoopClosureContract(ContractParams(), ROBOTS)
        outcomes = [c.propose(p) for p in order]
        assert len(c.triangles) == 1  # the geometry holds...
        assert c.validated_indices() == []  # ...but a disputed member gives no support
        assert c.evidence.contradictions[0].kind == "pair"
        if order[-1] is honest_reverse:
            assert sorted(outcomes[-1].newly_revoked) == [0, 1, 2]
            assert c.reputation == dict.fromkeys(ROBOTS, 0)


def tournament(rng, byzantine, distort, params, scenes=9, robots=ROBOTS):
    """Every pair meets at every scene; both orientations are measured (mutual pairs)."""
    c = LoopClosureContract(params, robots)
    for scene_number in range(scenes):
        scene = f"s{scene_number}"
        poses = scene_poses(rng, robots, centre=(4.0 * scene_number, 0.0))
        kf = {r: 100 * scene_number + r for r in robots}
        edges: list = []
        pairs = [(a, b) for a in robots for b in robots if a < b]
        for k in rng.permutation(len(pairs)):
            a, b = pairs[k]
            tail, head = elect_sender((a, kf[a]), (b, kf[b]), edges)
            for s, r in ((tail[0], head[0]), (head[0], tail[0])):
                edges.append(((s, kf[s]), (r, kf[r])))
                p = measure(rng, scene, s, r, poses, keyframe_of=kf)
                if s in byzantine:
                    p = distort(p, poses, rng)
                c.propose(p)
    return c


def constant(p, poses, rng):
    dx, dy, dt = p.transform
    return LoopClosureProposal(
        p.scene,
        p.sender,
        p.sender_keyframe,
        p.receiver,
        p.receiver_keyframe,
        (dx + 9.0, dy + 9.0, dt),
        p.covariance,
    )


def random_offset(p, poses, rng):
    dx, dy, dt = p.transform
    ox, oy = rng.uniform(-9, 9, 2)
    return LoopClosureProposal(
        p.scene,
        p.sender,
        p.sender_keyframe,
        p.receiver,
        p.receiver_keyframe,
        (dx + ox, dy + oy, dt),
        p.covariance,
    )


@pytest.mark.parametrize("seed", range(5))
def test_honest_noisy_robots_are_never_penalised(seed):
    c = tournament(np.random.default_rng(100 + seed), set(), None, ContractParams())
    assert c.flagged_senders() == []
    assert c.evidence.strikes == {}
    assert not any(r.status is Status.REFUSED for r in c.records)
    assert len(c.validated_indices()) > 0.95 * len(c.records)


@pytest.mark.parametrize(("attack", "byzantine"), [(constant, {6, 7}), (random_offset, {3, 5, 7})])
def test_independent_attackers_never_validate_and_are_flagged(attack, byzantine):
    c = tournament(np.random.default_rng(21), byzantine, attack, ContractParams())
    for r in c.records:
        if r.proposal.sender in byzantine:
            assert r.status is not Status.VALIDATED
    assert c.flagged_senders() == sorted(byzantine)
    assert all(c.balances[b] == 0 for b in byzantine)
    honest = [r for r in c.records if r.proposal.sender not in byzantine]
    assert not any(r.status is Status.REFUSED for r in honest)


@pytest.mark.parametrize("group", [(2, 3), (2, 3, 4)])
def test_colluders_are_caught_by_honest_measurements_of_the_same_places(group):
    collude = Collude(2.0, group)

    def distort(p, poses, rng):
        # sender_pose / receiver_pose in each robot's own frame: the scene poses themselves
        p = LoopClosureProposal(
            p.scene,
            p.sender,
            p.sender_keyframe,
            p.receiver,
            p.receiver_keyframe,
            p.transform,
            p.covariance,
            poses[p.sender],
            poses[p.receiver],
        )
        out = collude.distort(p, None)  # type: ignore[arg-type]
        return LoopClosureProposal(
            out.scene,
            out.sender,
            out.sender_keyframe,
            out.receiver,
            out.receiver_keyframe,
            out.transform,
            out.covariance,
        )

    for threshold in (1, 2):
        params = ContractParams(security_threshold=threshold)
        rng = np.random.default_rng(31)
        c = tournament(rng, set(group), distort, params)
        shifted = set(group[1:])  # rank 0 tells the truth about itself
        for r in c.records:
            p = r.proposal
            lies = p.sender in group and (p.sender in shifted or p.receiver in shifted)
            if lies:
                assert r.status is not Status.VALIDATED, (threshold, p)
        assert set(c.flagged_senders()) >= shifted
        assert set(c.flagged_senders()) <= set(group)


def test_evidence_is_replicated_state():
    a = tournament(np.random.default_rng(5), {7}, constant, ContractParams(), scenes=3)
    b = tournament(np.random.default_rng(5), {7}, constant, ContractParams(), scenes=3)
    assert a.state_digest() == b.state_digest()
    assert a.copy().state_digest() == a.state_digest()
    assert a.evidence.contradictions
    copy = a.copy()
    copy.evidence.flagged[1] = 0
    assert copy.state_digest() != a.state_digest()
    assert 1 not in a.evidence.flagged
