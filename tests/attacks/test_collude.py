"""``collude:D``: a group whose triangles close, and the security threshold that stops it.

A distorted loop closure of the group reaches security level ``(colluders - 2) + (honest
witnesses of the anchor)`` (see ``node.attacks``); the threshold one above that stops it.
"""

from __future__ import annotations

import math

import pytest
from attack_harness import Swarm

from contracts import ContractParams, LoopClosureContract, Status
from contracts.se2 import se2_between
from node.attacks import Collude, parse_attack

D = 2.0
SCENE = "plaza"


def colluding_swarm(colluders: list[int], witnesses: int, threshold: int, n: int = 8) -> Swarm:
    """``colluders`` (anchor first) close every triangle they can around the loop closure
    ``anchor -> second``; ``witnesses`` honest robots each measure the anchor, honestly."""
    attacks = {r: f"collude:{D}" for r in colluders}
    swarm = Swarm(n, attacks, threshold=threshold, noise=(0.02, 0.004))
    honest = [r for r in range(n) if r not in colluders]
    swarm.world.around((0.0, 0.0), range(n), keyframe=10)
    anchor, second, *others = sorted(colluders)
    v = {r: (r, 10) for r in range(n)}
    swarm.measure(SCENE, v[anchor], v[second])
    for c in others:  # third colluders: second -> c -> anchor
        swarm.measure(SCENE, v[second], v[c])
        swarm.measure(SCENE, v[c], v[anchor])
    for w in honest[:witnesses]:  # honest witnesses: second -> w (a colluder's) -> anchor
        swarm.measure(SCENE, v[second], v[w])
        swarm.measure(SCENE, v[w], v[anchor])
    swarm.advance(30.0)
    return swarm


@pytest.mark.parametrize(
    ("colluders", "witnesses", "level"),
    [
        ([5, 6, 7], 0, 1),
        ([4, 5, 6, 7], 0, 2),
        ([6, 7], 1, 1),
        ([6, 7], 2, 2),
        ([5, 6, 7], 1, 2),
    ],
)
def test_the_threshold_above_the_level_stops_the_group(
    colluders: list[int], witnesses: int, level: int
) -> None:
    anchor, second = sorted(colluders)[:2]
    for threshold, validated in ((level, True), (level + 1, False)):
        swarm = colluding_swarm(colluders, witnesses, threshold)
        record = swarm.record((anchor, 10), (second, 10))
        assert record.security_level == level
        assert (record.status is Status.VALIDATED) is validated, (threshold, record)
        assert len(swarm.honest_heads()) == 1


def test_a_validated_colluding_closure_is_really_distorted() -> None:
    swarm = colluding_swarm([5, 6, 7], witnesses=0, threshold=1)
    truth = se2_between(swarm.world.poses[(5, 10)], swarm.world.poses[(6, 10)])
    record = swarm.record((5, 10), (6, 10))
    assert record.status is Status.VALIDATED
    error = math.dist(record.proposal.transform[:2], truth[:2])
    assert error == pytest.approx(D * math.sqrt(2), abs=0.1)  # the shift of rank 1
    # every colluder's loop closure validated; reputations earned without a true triangle
    assert {r.proposal.sender for r in swarm.validated()} == {5, 6, 7}
    contract = swarm.observer().ledger.state.contract
    assert contract.reputation[5] == contract.reputation[6] == contract.reputation[7] == 1


def test_two_colluders_alone_close_nothing() -> None:
    swarm = colluding_swarm([6, 7], witnesses=0, threshold=1)
    assert swarm.record((6, 10), (7, 10)).security_level == 0
    assert swarm.validated() == []


def test_honest_measurements_of_a_shifted_colluder_never_validate() -> None:
    swarm = Swarm(4, {2: f"collude:{D}", 3: f"collude:{D}"}, noise=(0.02, 0.004))
    swarm.world.around((0.0, 0.0), range(4), keyframe=10)
    v = {r: (r, 10) for r in range(4)}
    # 0 -> 3 (true) -> 1 ... where 3 -> 1 is the shifted colluder's claim
    swarm.measure(SCENE, v[0], v[3])
    swarm.measure(SCENE, v[3], v[1])
    swarm.measure(SCENE, v[1], v[0])
    swarm.advance(30.0)
    assert [r.status for r in swarm.records()] == [Status.PENDING] * 3
    # an honest control triangle in the same scene validates
    swarm.world.around((0.0, 0.0), range(4), keyframe=20)
    swarm.measure(SCENE, (0, 20), (1, 20))
    swarm.measure(SCENE, (1, 20), (2, 20))  # 2 is the anchor: its claims are true about itself
    swarm.measure(SCENE, (2, 20), (0, 20))
    swarm.advance(30.0)
    assert {r.proposal.sender for r in swarm.validated()} == {0, 1, 2}


def test_group_geometry_composes_to_identity_on_every_cycle() -> None:
    attack = parse_attack("collude:3@4,5,6")
    assert isinstance(attack, Collude) and attack.group == (4, 5, 6)
    assert attack.claimed_shift(4) == (0.0, 0.0, 0.0)  # the anchor
    assert attack.claimed_shift(6) == (6.0, 6.0, 0.0)
    assert attack.claimed_shift(1) == (0.0, 0.0, 0.0)  # outside the group


def test_the_same_group_with_inconsistent_offsets_validates_nothing() -> None:
    """What makes the group work is consistency: ``constant:D`` on the same robots, the same
    measurements, closes no triangle."""
    swarm = Swarm(8, {r: f"constant:{D}" for r in (5, 6, 7)}, noise=(0.02, 0.004))
    swarm.world.around((0.0, 0.0), range(8), keyframe=10)
    for tail, head in ((5, 6), (6, 7), (7, 5)):
        swarm.measure(SCENE, (tail, 10), (head, 10))
    swarm.advance(30.0)
    assert [r.security_level for r in swarm.records()] == [0, 0, 0]


def dense_collusion(contract: ContractParams) -> tuple[list, LoopClosureContract]:
    """Two colluders (6, 7; 6 the anchor) in a dense 8-robot swarm, 600 s."""
    from bftslam.inprocess import run_in_process
    from bftslam.run_config import RunConfig
    from simulator.scenario import default_scenario

    scenario = default_scenario().with_overrides(comm_range=100.0, duration_s=600.0)
    spec = RunConfig(
        scenario,
        byzantine=(6, 7),
        attack="collude:2@6,7",
        seed=3,
        node_overrides={"pgo_interval_s": 1e9},
        contract=contract,
    )
    result = run_in_process(spec)
    truth = result.simulation.keyframe_ground_truth
    distorted = []
    observer = result.nodes[0].ledger.state.contract
    for r in observer.records:
        p = r.proposal
        t = se2_between(truth[p.sender][p.sender_keyframe], truth[p.receiver][p.receiver_keyframe])
        if r.status is Status.VALIDATED and math.dist(t[:2], p.transform[:2]) > 1.0:
            distorted.append(r)
    return distorted, observer


def test_in_a_dense_swarm_honest_witnesses_lift_two_colluders_past_threshold_2() -> None:
    """The weakness the formula predicts, under the thesis's rules: robots meeting at the same
    scenes keep witnessing the anchor, so the anchor's distorted closures to its partner reach
    level 3 (two colluders, two honest witnesses) and pass a threshold of 2."""
    distorted, _ = dense_collusion(ContractParams.thesis(security_threshold=2))
    assert distorted
    for r in distorted:
        assert (r.proposal.sender, r.proposal.receiver) == (6, 7)  # anchor -> shifted partner
        assert r.security_level >= 2
        assert all(s - {6, 7} for s in r.robot_sets)  # every triangle has an honest witness


@pytest.mark.parametrize("threshold", [1, 2])
def test_negative_evidence_flags_the_shifted_colluder_in_a_dense_swarm(threshold: int) -> None:
    """With negative evidence (the default) the honest robots' mutual measurements of the
    shifted colluder dispute it: nothing distorted validates, and no honest robot is flagged
    (in 600 s the shifted one may not yet have three credible accusers)."""
    distorted, contract = dense_collusion(ContractParams(security_threshold=threshold))
    assert distorted == []
    assert set(contract.flagged_senders()) <= {7}
    assert any(r.disputed for r in contract.records if r.proposal.sender == 7)
    honest = [r for r in contract.records if r.proposal.sender < 6]
    assert not any(r.status is Status.REFUSED for r in honest)
