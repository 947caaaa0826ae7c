"""The message stream: determinism, structure, loop-closure geometry, triangles."""

from __future__ import annotations

import itertools
import math

import pytest

from contracts import ContractParams, LoopClosureContract
from contracts.se2 import se2_between, se2_compose, se2_inverse
from node.messages import (
    ClockTick,
    GroundTruth,
    KeyframeMsg,
    LoopClosureMeasurement,
    Message,
    ProximityGraph,
    RobotStates,
    SceneObservation,
    decode_message,
    encode_message,
)
from simulator.scenario import default_scenario
from simulator.simulation import Simulation


@pytest.fixture(scope="module")
def full_run() -> tuple[Simulation, list[Message]]:
    """One default 2400 s run (seed 1), shared by the tests below (~2 s)."""
    sim = Simulation(default_scenario(), seed=1)
    return sim, list(sim.run())


def test_same_seed_same_stream_bit_for_bit() -> None:
    a = b"\n".join(encode_message(m) for m in Simulation(seed=3).run(300.0))
    b = b"\n".join(encode_message(m) for m in Simulation(seed=3).run(300.0))
    c = b"\n".join(encode_message(m) for m in Simulation(seed=4).run(300.0))
    assert a == b
    assert a != c


def test_step_and_run_agree() -> None:
    sim = Simulation(seed=2)
    stepped = [m for _ in range(50) for m in sim.step()]
    assert stepped == list(Simulation(seed=2).run(5.0))
    assert sim.t == 5.0


def test_stream_structure(full_run: tuple[Simulation, list[Message]]) -> None:
    sim, stream = full_run
    sc = sim.scenario
    ticks = [m.t for m in stream if isinstance(m, ClockTick)]
    assert ticks[0] == 0.0 and len(ticks) == round(sc.duration_s / sc.clock_period_s) + 1
    assert all(math.isclose(b - a, sc.clock_period_s) for a, b in itertools.pairwise(ticks))
    times = [m.t for m in stream]
    assert times == sorted(times)
    prox = [m.t for m in stream if isinstance(m, ProximityGraph)]
    assert prox[0] == 0.0
    assert max(b - a for a, b in itertools.pairwise(prox)) <= sc.proximity_period_s + 1e-9
    states = [m for m in stream if isinstance(m, RobotStates)]
    assert len(states[0].poses) == sc.n_robots
    for m in stream[:2000]:
        assert decode_message(encode_message(m)) == m


def test_keyframes_are_consistent(full_run: tuple[Simulation, list[Message]]) -> None:
    sim, stream = full_run
    sc = sim.scenario
    gt = sim.keyframe_ground_truth
    last: dict[int, KeyframeMsg] = {}
    kf_truth: dict[tuple[int, int], GroundTruth] = {}
    for m in stream:
        if isinstance(m, GroundTruth) and m.keyframe is not None:
            kf_truth[(m.robot, m.keyframe)] = m
        if not isinstance(m, KeyframeMsg):
            continue
        prev = last.get(m.robot)
        if prev is None:
            assert m.keyframe == 0 and m.pose == (0.0, 0.0, 0.0) and m.odometry == (0.0, 0.0, 0.0)
        else:
            assert m.keyframe == prev.keyframe + 1
            composed = se2_compose(prev.pose, m.odometry)
            assert all(
                math.isclose(a, b, abs_tol=1e-9) for a, b in zip(composed, m.pose, strict=True)
            )
            step = se2_between(gt[m.robot][prev.keyframe], gt[m.robot][m.keyframe])
            assert math.hypot(step[0], step[1]) <= sc.keyframe_distance + 0.02
            assert m.covariance[0] > 0 and m.covariance[8] > 0
        last[m.robot] = m
    assert len(last) == sc.n_robots
    assert all(len(gt[r]) == last[r].keyframe + 1 for r in last)
    assert all(kf_truth[(r, k)].pose == p for r, kfs in gt.items() for k, p in kfs.items())
    assert sim.true_initial_poses == tuple(gt[r][0] for r in range(sc.n_robots))


def test_loop_closures_measure_true_relative_pose(
    full_run: tuple[Simulation, list[Message]],
) -> None:
    sim, stream = full_run
    sc = sim.scenario
    gt = sim.keyframe_ground_truth
    seen_keyframes: set[tuple[int, int]] = set()
    anchors: dict[tuple[int, str], list[int]] = {}
    in_range: tuple[tuple[int, int], ...] = ()
    lcs: list[LoopClosureMeasurement] = []
    for m in stream:
        if isinstance(m, KeyframeMsg):
            seen_keyframes.add((m.robot, m.keyframe))
        elif isinstance(m, SceneObservation):
            assert (m.robot, m.keyframe) in seen_keyframes
            kept = anchors.setdefault((m.robot, m.scene), [])
            assert not kept or kept[-1] < m.keyframe  # a new anchor per visit by default
            kept.append(m.keyframe)
        elif isinstance(m, ProximityGraph):
            in_range = m.edges
        elif isinstance(m, LoopClosureMeasurement):
            lcs.append(m)
            # endpoints: among the anchors_per_scene latest anchors of each robot at the scene
            recent = sc.anchors_per_scene
            assert m.sender_keyframe in anchors[(m.sender, m.scene)][-recent:]
            assert m.receiver_keyframe in anchors[(m.receiver, m.scene)][-recent:]
            assert (min(m.sender, m.receiver), max(m.sender, m.receiver)) in in_range
            truth = se2_between(
                gt[m.sender][m.sender_keyframe], gt[m.receiver][m.receiver_keyframe]
            )
            ex, ey, et = se2_compose(se2_inverse(truth), m.transform)
            assert abs(ex) < 5 * sc.lc_sigma_translation and abs(ey) < 5 * sc.lc_sigma_translation
            assert abs(et) < 5 * sc.lc_sigma_rotation
            odom = sim.keyframe_odometry
            assert m.sender_pose == odom[m.sender][m.sender_keyframe]
            assert m.receiver_pose == odom[m.receiver][m.receiver_keyframe]
            # anchors lie within the scene radius of the scene centre
            spec = next(s for s in sc.scenes if s.name == m.scene)
            for robot, kf in ((m.sender, m.sender_keyframe), (m.receiver, m.receiver_keyframe)):
                x, y, _ = gt[robot][kf]
                assert math.hypot(x - spec.x, y - spec.y) <= sc.scene_radius
    assert len(lcs) >= 20
    directed = [
        (m.scene, (m.sender, m.sender_keyframe), (m.receiver, m.receiver_keyframe)) for m in lcs
    ]
    assert len(directed) == len(set(directed))  # one measurement per directed vertex pair
    if sc.mutual_loop_closures:  # ... and both robots of a rendezvous measure
        assert {(s, head, tail) for s, tail, head in directed} == set(directed)
    assert lcs == sim.loop_closures


def test_single_anchor_mode_measures_each_pair_once() -> None:
    sc = default_scenario().with_overrides(
        reanchor_per_visit=False, anchors_per_scene=1, mutual_loop_closures=False
    )
    sim = Simulation(sc, seed=1)
    anchors: dict[tuple[int, str], int] = {}
    lcs: list[LoopClosureMeasurement] = []
    for m in sim.run(1200.0):
        if isinstance(m, SceneObservation):
            assert (m.robot, m.scene) not in anchors  # first visit only
            anchors[(m.robot, m.scene)] = m.keyframe
        elif isinstance(m, LoopClosureMeasurement):
            assert anchors[(m.sender, m.scene)] == m.sender_keyframe
            assert anchors[(m.receiver, m.scene)] == m.receiver_keyframe
            lcs.append(m)
    assert lcs
    pairs = [(m.scene, frozenset((m.sender, m.receiver))) for m in lcs]
    assert len(pairs) == len(set(pairs))  # one measurement per robot pair and scene


def test_election_lets_triangles_close(full_run: tuple[Simulation, list[Message]]) -> None:
    sim, _ = full_run
    contract = LoopClosureContract(ContractParams(), range(sim.scenario.n_robots))
    for lc in sim.loop_closures:
        outcome = contract.propose(lc.to_proposal().validated())
        assert outcome.reason is None
    assert len(contract.triangles) >= 1
    assert contract.validated_indices()
    for triangle in contract.triangles:
        senders = {contract.records[i].proposal.sender for i in triangle}
        assert len(senders) == 3


def test_reanchoring_gives_more_anchors() -> None:
    sc = default_scenario().with_overrides(reanchor_per_visit=True)
    sim = Simulation(sc, seed=1)
    obs = [m for m in sim.run(900.0) if isinstance(m, SceneObservation)]
    per = [(m.robot, m.scene) for m in obs]
    assert len(per) > len(set(per))
    first = Simulation(sc.with_overrides(reanchor_per_visit=False), seed=1)
    first_obs = [m for m in first.run(900.0) if isinstance(m, SceneObservation)]
    assert len(first_obs) == len(set(per)) < len(obs)
