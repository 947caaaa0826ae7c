"""The whole-stream engine (``contracts.batch``) gives ``propose``'s outcome, bit for bit."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from bftslam.cli import main
from bftslam.workloads import random_meetings
from contracts import ContractParams, LoopClosureContract, RefusalReason, Status
from contracts.batch import (
    MAX_BATCH_ROTATION_TOLERANCE,
    StreamOutcome,
    _geometry,
    evaluate_stream,
    triangle_gates,
)
from contracts.loop_closure import edge_geometry, fast_triangle_holds
from tests.contracts.builders import measure, scene_poses
from tests.contracts.test_contract_differential import ROBOTS, params_strategy, proposal_stream


def sequential(proposals, params, accounts):
    contract = LoopClosureContract(params, accounts)
    for p in proposals:
        contract.propose(p)
    return contract


def assert_same(outcome: StreamOutcome, contract: LoopClosureContract) -> None:
    assert outcome.statuses == [r.status for r in contract.records]
    assert outcome.reasons == [r.reason for r in contract.records]
    assert outcome.levels == [r.security_level for r in contract.records]
    assert outcome.triangles.tolist() == [list(t) for t in contract.triangles]
    assert outcome.reputation == contract.reputation
    assert outcome.balances == contract.balances


def reproposes_a_broke_edge(contract: LoopClosureContract) -> bool:
    """Whether an edge refused for balance was accepted later (the batch engine's one
    structural fallback)."""
    broke = set()
    for r in contract.records:
        if r.reason is RefusalReason.INSUFFICIENT_BALANCE:
            broke.add(r.proposal.edge_key)
        elif r.status is not Status.REFUSED and r.proposal.edge_key in broke:
            return True
    return False


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params_strategy, proposal_stream(), st.booleans(), st.booleans())
def test_batch_matches_propose(params, stream, wide_rotation, evidence):
    params = replace(params, negative_evidence=evidence)
    if wide_rotation and stream:  # one transform outside [-pi, pi], same rotation
        x, y, t = stream[0].transform
        stream = [replace(stream[0], transform=(x, y, t + 2 * math.pi)), *stream[1:]]
    contract = sequential(stream, params, ROBOTS)
    outcome = evaluate_stream(stream, params, ROBOTS)
    if outcome is None:
        event("fallback")
        assert not evidence and reproposes_a_broke_edge(contract)
        return
    event(f"triangles: {min(len(contract.triangles), 3)}")
    event(f"broke: {any(r.reason is RefusalReason.INSUFFICIENT_BALANCE for r in contract.records)}")
    assert_same(outcome, contract)


@pytest.mark.parametrize(("threshold", "initial_balance"), [(1, 50), (2, 100), (3, 100)])
def test_dense_stream_with_byzantines_and_broke_senders(threshold, initial_balance):
    proposals = random_meetings(4500, robots=16, scenes=40, seed=4, byzantine=frozenset({14, 15}))
    params = ContractParams(security_threshold=threshold, initial_balance=initial_balance)
    contract = sequential(proposals, params, range(16))
    assert sum(r.reason is RefusalReason.INSUFFICIENT_BALANCE for r in contract.records) > 300
    assert len(contract.triangles) > 200
    outcome = evaluate_stream(proposals, params, range(16))
    assert outcome is not None
    assert_same(outcome, contract)


def test_reproposal_of_an_edge_refused_for_balance_falls_back(tmp_path, capsys):
    """Robot 1 can pay one stake; its second proposal is refused, its first is validated by a
    triangle (reward), and the refused edge is proposed again and accepted: its triangles
    were never computed, so the batch engine hands the stream to ``propose``."""
    poses = scene_poses(np.random.default_rng(3), [1, 2, 3])
    rng = np.random.default_rng(4)
    first = measure(rng, "s", 1, 2, poses)
    broke = measure(rng, "t", 1, 3, poses)
    stream = [first, broke, measure(rng, "s", 2, 3, poses), measure(rng, "s", 3, 1, poses), broke]
    # The thesis's rules: with negative evidence the bookkeeping is the contract's own and
    # there is no fallback (test_batch_with_evidence_has_no_fallback).
    params = ContractParams.thesis(initial_balance=1)
    contract = sequential(stream, params, [1, 2, 3])
    assert contract.records[1].reason is RefusalReason.INSUFFICIENT_BALANCE
    assert contract.records[4].status is Status.PENDING
    assert reproposes_a_broke_edge(contract)
    assert evaluate_stream(stream, params, [1, 2, 3]) is None
    path = tmp_path / "p.jsonl"
    path.write_text("".join(json.dumps(p.to_dict()) + "\n" for p in stream))
    args = ["contract", "replay", str(path), "--initial-balance", "1"]
    args += ["--negative-evidence", "0", "--covariance-ratio", "0"]
    assert main([*args, "--engine", "auto"]) == 0
    auto = capsys.readouterr().out
    assert main([*args, "--engine", "sequential"]) == 0
    assert capsys.readouterr().out == auto
    assert main([*args, "--engine", "batch"]) == 2


def test_wide_rotation_tolerance_is_left_to_propose():
    proposals = random_meetings(25, robots=4, scenes=5, seed=2)
    params = ContractParams(rotation_tolerance=MAX_BATCH_ROTATION_TOLERANCE)
    assert evaluate_stream(proposals, params, range(4)) is None


def test_vectorised_gate_decides_as_the_scalar_gate_near_every_boundary():
    """60,000 random triangles whose residuals straddle the translation, rotation and
    chi-square boundaries; the array gate must decide each as ``fast_triangle_holds``."""
    rng = np.random.default_rng(7)
    n = 60_000
    from contracts import LoopClosureProposal

    def proposal(x, y, t, cov):
        return LoopClosureProposal("s", 0, 0, 1, 1, (float(x), float(y), float(t)), cov)

    covs = [
        None,
        (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 1e-4),
        (0.01, 0.002, 0.0, 0.002, 0.004, 0.0, 0.0, 0.0, 4e-4),
    ]
    # Closed triangles: t3 = inv(t1 t2), then a residual offset scaled around each boundary.
    a = rng.uniform(-4, 4, size=(n, 2))
    b = rng.uniform(-4, 4, size=(n, 2))
    ta, tb = rng.uniform(-math.pi, math.pi, size=(2, n))
    proposals = []
    params = ContractParams()
    for k in range(n):
        t1 = (a[k, 0], a[k, 1], ta[k])
        t2 = (b[k, 0], b[k, 1], tb[k])
        c1, s1 = math.cos(t1[2]), math.sin(t1[2])
        x12 = t1[0] + c1 * t2[0] - s1 * t2[1]
        y12 = t1[1] + s1 * t2[0] + c1 * t2[1]
        t12 = t1[2] + t2[2]
        c, s = math.cos(t12), math.sin(t12)
        which = k % 3
        scale = rng.uniform(0.97, 1.03)
        angle = rng.uniform(-math.pi, math.pi)
        dx = dy = dt = 0.0
        if which == 0:
            dx = scale * params.translation_tolerance * math.cos(angle)
            dy = scale * params.translation_tolerance * math.sin(angle)
        elif which == 1:
            dt = scale * params.rotation_tolerance * (1 if angle > 0 else -1)
        else:  # covariances from far too small to ample: both sides of the chi-square gate
            dx, dy = rng.normal(0, 0.1, size=2)
        t3 = (-c * x12 - s * y12 + dx, s * x12 - c * y12 + dy, -t12 + dt)
        t3 = (t3[0], t3[1], math.remainder(t3[2], 2 * math.pi))
        cov, cov3 = covs[k % len(covs)] if k % 7 else covs[1], covs[(k // 3) % 3]
        if which == 2:
            shrink = math.exp(rng.uniform(math.log(1e-3), 0.0))
            cov, cov3 = (tuple(v * shrink for v in covs[2]),) * 2
        proposals += [proposal(*t1, cov), proposal(*t2, cov), proposal(*t3, cov3)]
    g = _geometry(proposals)
    i1 = np.arange(0, 3 * n, 3)
    vector = triangle_gates(g, i1, i1 + 1, i1 + 2, params)
    geometry = [edge_geometry(p) for p in proposals]
    scalar = np.array([fast_triangle_holds(*geometry[3 * k : 3 * k + 3], params) for k in range(n)])
    for which in range(3):  # both sides of each boundary are exercised
        assert 0.1 < scalar[which::3].mean() < 0.9
    assert np.array_equal(vector, scalar)


def test_replay_engines_print_identical_json(tmp_path, capsys):
    proposals = random_meetings(2000, robots=16, scenes=20, seed=3, byzantine=frozenset({15}))
    proposals += proposals[:50]  # replays
    path = tmp_path / "p.jsonl"
    path.write_text("".join(json.dumps(p.to_dict()) + "\n" for p in proposals))
    outputs = []
    for engine in ("auto", "batch", "sequential"):
        assert main(["contract", "replay", str(path), "--engine", engine]) == 0
        outputs.append(capsys.readouterr().out)
    assert outputs[0] == outputs[1] == outputs[2]
    assert "replay" in outputs[0] and '"validated"' in outputs[0]


def test_batch_engine_refuses_a_stream_it_cannot_evaluate(tmp_path, capsys):
    proposals = random_meetings(25, robots=4, scenes=5, seed=2)
    path = tmp_path / "p.jsonl"
    path.write_text("".join(json.dumps(p.to_dict()) + "\n" for p in proposals))
    args = ["contract", "replay", str(path), "--rotation-tolerance", "2"]
    assert main([*args, "--engine", "batch"]) == 2
    err = capsys.readouterr().err
    assert "sequential engine" in err and len(err.strip().splitlines()) == 1
    assert main([*args, "--engine", "auto"]) == 0
