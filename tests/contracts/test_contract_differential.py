"""Differential test: the incremental contract agrees with the thesis-style reference.

Streams mix honest measurements from one consistent set of world poses, Byzantine offsets,
replays, duplicates, self-loops, unknown robots, and parameters that make senders go broke.
"""

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from contracts import ContractParams, LoopClosureContract, LoopClosureProposal
from contracts.se2 import se2_between
from tests.contracts.reference_contract import ReferenceContract

ROBOTS = [0, 1, 2, 3, 4]
SCENES = ["a", "b"]
KEYFRAMES = [0, 1]


@st.composite
def world(draw):
    coord = st.floats(-3, 3, allow_nan=False)
    return {
        (s, r, k): (draw(coord), draw(coord), draw(st.floats(-3.1, 3.1)))
        for s in SCENES
        for r in ROBOTS
        for k in KEYFRAMES
    }


@st.composite
def proposal_stream(draw):
    poses = draw(world())

    def edge(scene, sender, ks, receiver, kr, offset=(0.0, 0.0)):
        p_s = poses[(scene, sender, ks)]
        p_r = poses.get((scene, receiver, kr), (0.0, 0.0, 0.0))
        dx, dy, dth = se2_between(p_s, p_r)
        noise = draw(st.floats(-0.05, 0.05))
        covariance = draw(st.sampled_from([None, (0.0025, 0, 0, 0, 0.0025, 0, 0, 0, 1e-4)]))
        transform = (dx + noise + offset[0], dy - noise + offset[1], dth)
        return LoopClosureProposal(
            scene, sender, ks, receiver, kr, transform, covariance=covariance
        )

    offsets = st.sampled_from([(9.0, 9.0), (-9.0, 2.0), (0.3, 0.0), (0.6, -0.2), (0.0, 0.0)])
    items = []
    for _ in range(draw(st.integers(1, 14))):
        kind = draw(st.sampled_from(["cycle"] * 3 + ["edge", "offset", "unknown", "self"]))
        scene = draw(st.sampled_from(SCENES))
        robots = draw(st.permutations(ROBOTS))
        kfs = [draw(st.sampled_from(KEYFRAMES)) for _ in range(3)]
        if kind == "cycle":
            bad = draw(st.integers(-1, 2))
            for i in range(3):
                j = (i + 1) % 3
                off = draw(offsets) if i == bad else (0.0, 0.0)
                items.append(edge(scene, robots[i], kfs[i], robots[j], kfs[j], off))
        elif kind in ("edge", "offset"):
            off = draw(offsets) if kind == "offset" else (0.0, 0.0)
            items.append(edge(scene, robots[0], kfs[0], robots[1], kfs[1], off))
        elif kind == "unknown":
            items.append(edge(scene, robots[0], kfs[0], 9, kfs[1]))
        else:
            items.append(edge(scene, robots[0], kfs[0], robots[0], kfs[1]))
    replays = draw(st.lists(st.sampled_from(items), max_size=4))
    return draw(st.permutations(items + replays))


params_strategy = st.builds(
    ContractParams,
    security_threshold=st.integers(1, 3),
    initial_balance=st.integers(0, 6),
    stake=st.integers(0, 2),
    reward=st.integers(0, 2),
    chi2_threshold=st.sampled_from([0.0, 21.108]),
    # The reference is the thesis's contract: no negative evidence (tests/contracts/
    # test_contract_evidence.py holds the evidence rules).
    negative_evidence=st.just(False),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params_strategy, proposal_stream())
def test_incremental_matches_reference(params, stream):
    fast = LoopClosureContract(params, ROBOTS)
    slow = ReferenceContract(params, ROBOTS)
    for proposal in stream:
        fast.propose(proposal)
        slow.propose(proposal)
        assert [
            (r.status.value, r.reason.value if r.reason else None, r.security_level)
            for r in fast.records
        ] == [(r.status, r.reason, len(r.robot_sets)) for r in slow.records]
        assert fast.balances == slow.balances
        assert fast.reputation == slow.reputation()
        assert sorted(fast.triangles) == sorted(slow.triangles)
    validated = len(fast.validated_indices())
    event(f"triangles: {min(len(fast.triangles), 3)}, validated: {min(validated, 3)}")
