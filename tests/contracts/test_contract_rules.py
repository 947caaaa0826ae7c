"""Behaviour of the loop-closure contract: triangles, levels, economics, refusals, election."""

import numpy as np
import pytest

from contracts import (
    ContractParams,
    InvalidProposal,
    LoopClosureContract,
    LoopClosureProposal,
    RefusalReason,
    Status,
    elect_sender,
)
from contracts.se2 import se2_between
from tests.contracts.builders import measure, scene_poses

ROBOTS = list(range(8))


def exact(sender, receiver, poses, scene="s1"):
    return measure(None, scene, sender, receiver, poses, covariance=False)


@pytest.fixture
def poses():
    return scene_poses(np.random.default_rng(7), ROBOTS)


def levels(contract):
    return [(r.status.value, r.security_level) for r in contract.records]


def test_thesis_security_level_example(poses):
    # 1->2, 2->3, 3->1, then 2->4, 4->1: 1->2 reaches level 2, the rest level 1.
    c = LoopClosureContract(ContractParams(), ROBOTS)
    for s, r in [(1, 2), (2, 3), (3, 1), (2, 4), (4, 1)]:
        c.propose(exact(s, r, poses))
    assert levels(c) == [
        ("validated", 2),
        ("validated", 1),
        ("validated", 1),
        ("validated", 1),
        ("validated", 1),
    ]
    assert c.triangles == [(0, 1, 2), (0, 3, 4)]
    assert c.reputation == {0: 0, 1: 2, 2: 2, 3: 1, 4: 1, 5: 0, 6: 0, 7: 0}
    # stake 1 returned with reward 1 for every validated closure
    assert c.balances[2] == 100 - 2 + 2 * 2
    assert c.balances[5] == 100


def test_threshold_two_needs_two_robot_sets(poses):
    c = LoopClosureContract(ContractParams(security_threshold=2), ROBOTS)
    for s, r in [(1, 2), (2, 3), (3, 1)]:
        c.propose(exact(s, r, poses))
    assert all(rec.status is Status.PENDING for rec in c.records)
    assert c.balances[1] == 99
    c.propose(exact(2, 4, poses))
    outcome = c.propose(exact(4, 1, poses))
    assert outcome.newly_validated == (0,)
    assert c.records[0].status is Status.VALIDATED
    assert [r.status for r in c.records[1:]] == [Status.PENDING] * 4


def test_lone_robot_cannot_close_a_triangle_with_its_own_edges(poses):
    # Robot 1 sends two edges of a cycle through robots 2 and 3; only one edge by another sender.
    c = LoopClosureContract(ContractParams(), ROBOTS)
    c.propose(exact(1, 2, poses))
    c.propose(LoopClosureProposal("s1", 1, 20, 3, 30, se2_between(poses[2], poses[3])))
    c.propose(exact(3, 1, poses))
    assert c.triangles == []
    # And a robot cannot close a triangle through two of its own keyframes either.
    c2 = LoopClosureContract(ContractParams(), ROBOTS)
    c2.propose(LoopClosureProposal("s1", 1, 10, 2, 20, se2_between(poses[1], poses[2])))
    c2.propose(LoopClosureProposal("s1", 2, 20, 1, 11, (0.0, 0.0, 0.0)))
    c2.propose(LoopClosureProposal("s1", 1, 11, 1, 10, (0.0, 0.0, 0.0)))
    assert c2.triangles == []
    assert c2.records[2].reason is RefusalReason.SELF_LOOP


def run_tournaments(rng, byzantine, attack, params=None):
    """Every pair of 8 robots meets once at each of 9 scenes, oriented by the election."""
    c = LoopClosureContract(params or ContractParams(), ROBOTS)
    for scene_number in range(9):
        scene = f"s{scene_number}"
        poses = scene_poses(rng, ROBOTS, centre=(4.0 * scene_number, 0.0))
        edges: list = []
        pairs = [(a, b) for a in ROBOTS for b in ROBOTS if a < b]
        for k in rng.permutation(len(pairs)):
            a, b = pairs[k]
            tail, head = elect_sender((a, 10 * a), (b, 10 * b), edges)
            edges.append((tail, head))
            sender, receiver = tail[0], head[0]
            if sender in byzantine:
                offset = (9.0, 9.0) if attack == "constant" else tuple(rng.uniform(-9, 9, 2))
            else:
                offset = (0.0, 0.0)
            c.propose(measure(rng, scene, sender, receiver, poses, offset=offset))
    return c


@pytest.mark.parametrize("attack", ["constant", "random"])
def test_a_byzantine_proposal_never_validates(attack):
    c = run_tournaments(np.random.default_rng(11), {7}, attack)
    byz = [r for r in c.records if r.proposal.sender == 7]
    honest = [r for r in c.records if r.proposal.sender != 7]
    assert byz and all(r.status is Status.PENDING and r.security_level == 0 for r in byz)
    assert c.reputation[7] == 0 and c.balances[7] == 100 - len(byz)
    assert all(c.reputation[h] > 0 for h in range(7))
    # The election orients pairs so that most honest edges close an all-honest triangle.
    validated = [r for r in honest if r.status is Status.VALIDATED]
    assert len(validated) >= 0.6 * len(honest)


@pytest.mark.parametrize("attack", ["constant", "random"])
def test_several_byzantines_validate_only_through_chance_triangles(attack):
    byzantine = {5, 6, 7}
    c = run_tournaments(np.random.default_rng(12), byzantine, attack)
    for r in c.records:
        if r.proposal.sender in byzantine and r.status is Status.VALIDATED:
            # robot_sets holds the sender set of every triangle the closure is in
            for senders in r.robot_sets:
                assert len(senders & byzantine) >= 2


def test_gate_accepts_noise_and_refuses_a_09m_error(poses):
    rng = np.random.default_rng(5)
    accepted = 0
    for _ in range(200):
        c = LoopClosureContract(ContractParams(), ROBOTS)
        for s, r in [(1, 2), (2, 3), (3, 1)]:
            c.propose(measure(rng, "s", s, r, poses))
        accepted += len(c.triangles)
    assert accepted == 200
    for direction in [(0.9, 0.0), (0.0, 0.9), (0.64, 0.64)]:
        c = LoopClosureContract(ContractParams(), ROBOTS)
        c.propose(measure(rng, "s", 1, 2, poses, offset=direction))
        c.propose(measure(rng, "s", 2, 3, poses))
        c.propose(measure(rng, "s", 3, 1, poses))
        assert c.triangles == []


def test_chi2_gate_uses_covariance(poses):
    # A 0.45 m error passes the 0.5 m tolerance gate but not the chi-square gate at 0.05 m noise.
    def run(params, covariance):
        c = LoopClosureContract(params, ROBOTS)
        c.propose(measure(None, "s", 1, 2, poses, offset=(0.45, 0.0), covariance=covariance))
        c.propose(measure(None, "s", 2, 3, poses, covariance=covariance))
        c.propose(measure(None, "s", 3, 1, poses, covariance=covariance))
        return len(c.triangles)

    assert run(ContractParams(), covariance=True) == 0
    assert run(ContractParams(), covariance=False) == 1
    assert run(ContractParams(chi2_threshold=0.0), covariance=True) == 1


def test_refusals_have_reasons_and_change_nothing_else(poses):
    c = LoopClosureContract(ContractParams(initial_balance=1), [1, 2, 3])
    first = exact(1, 2, poses)
    c.propose(first)
    before = (dict(c.balances), c.state_digest())
    cases = [
        (first, RefusalReason.REPLAY),
        (LoopClosureProposal("s1", 1, 10, 2, 20, (0.0, 0.0, 0.0)), RefusalReason.DUPLICATE),
        (exact(1, 3, poses), RefusalReason.INSUFFICIENT_BALANCE),
        (exact(9, 2, {**poses, 9: (0, 0, 0)}), RefusalReason.UNKNOWN_SENDER),
        (exact(2, 9, {**poses, 9: (0, 0, 0)}), RefusalReason.UNKNOWN_RECEIVER),
        (LoopClosureProposal("s1", 2, 1, 2, 2, (0.0, 0.0, 0.0)), RefusalReason.SELF_LOOP),
    ]
    for proposal, reason in cases:
        outcome = c.propose(proposal)
        assert (outcome.status, outcome.reason) == (Status.REFUSED, reason)
        assert c.balances == before[0]
    assert c.records[0].status is Status.PENDING


def test_invalid_proposals_raise():
    good = dict(
        scene="s",
        sender=1,
        sender_keyframe=2,
        receiver=3,
        receiver_keyframe=4,
        transform=[0.0, 0.0, 0.0],
    )
    assert LoopClosureProposal.from_dict(good).tail == (1, 2)
    bad = [
        {**good, "transform": [0.0, float("nan"), 0.0]},
        {**good, "transform": [0.0, 0.0]},
        {**good, "sender": -1},
        {**good, "sender": True},
        {**good, "scene": ""},
        {**good, "covariance": [[1, 0, 0], [0, 1, 0]]},
        {**good, "covariance": [[1, 2, 0], [0, 1, 0], [0, 0, 1]]},
        {**good, "extra": 1},
        {k: v for k, v in good.items() if k != "scene"},
    ]
    for data in bad:
        with pytest.raises(InvalidProposal):
            LoopClosureProposal.from_dict(data)


def test_election_completes_triangles_then_extends_paths():
    edges: list = []
    tail, head = elect_sender((1, 0), (2, 0), edges)
    assert (tail, head) == ((1, 0), (2, 0))  # tie-break: lower robot sends
    edges.append((tail, head))
    assert elect_sender((3, 0), (2, 0), edges) == ((2, 0), (3, 0))  # extends 1->2
    edges.append(((2, 0), (3, 0)))
    assert elect_sender((1, 0), (3, 0), edges) == ((3, 0), (1, 0))  # completes 1->2->3->1
    with pytest.raises(ValueError):
        elect_sender((1, 0), (1, 5), edges)


def test_state_digest_is_deterministic_and_sensitive(poses):
    def build(order):
        c = LoopClosureContract(ContractParams(), ROBOTS)
        for s, r in order:
            c.propose(exact(s, r, poses))
        return c

    a = build([(1, 2), (2, 3), (3, 1)])
    b = build([(1, 2), (2, 3), (3, 1)])
    assert a.state_digest() == b.state_digest()
    assert a.copy().state_digest() == a.state_digest()
    assert build([(1, 2), (2, 3)]).state_digest() != a.state_digest()
    copy = a.copy()
    copy.propose(exact(2, 4, poses))
    assert len(a.records) == 3  # the copy is independent
