"""PoseGraph value types: idempotence, out-of-order keyframes, dead reckoning."""

from __future__ import annotations

import math

import pytest

from contracts.proposal import LoopClosureProposal
from contracts.se2 import IDENTITY, se2_compose
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph, is_covariance

COV = (1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4)
STEP = (1.0, 0.0, math.pi / 2)


def test_dead_reckoning_composes_odometry_from_the_origin() -> None:
    graph = PoseGraph()
    for kf in range(1, 5):
        assert graph.add_keyframe(7, kf, STEP, COV)
    dr = graph.dead_reckoning(7)
    assert dr[0] == IDENTITY
    assert dr[1] == pytest.approx((1.0, 0.0, math.pi / 2))
    assert dr[2] == pytest.approx((1.0, 1.0, math.pi))
    assert dr[4][:2] == pytest.approx((0.0, 0.0), abs=1e-12)
    assert graph.num_keyframes(7) == 5


def test_add_keyframe_is_idempotent_and_first_version_wins() -> None:
    graph = PoseGraph()
    assert graph.add_keyframe(1, 1, STEP, COV)
    assert not graph.add_keyframe(1, 1, STEP, COV)
    assert not graph.add_keyframe(1, 1, (5.0, 0.0, 0.0), COV)
    assert graph.dead_reckoning(1)[1] == pytest.approx(STEP)
    assert len(graph.odometry_edges(1)) == 1


def test_out_of_order_keyframes_use_only_the_contiguous_prefix() -> None:
    graph = PoseGraph()
    graph.add_keyframe(2, 3, STEP, COV)
    graph.add_keyframe(2, 1, STEP, COV)
    assert graph.num_keyframes(2) == 2
    assert graph.num_pending(2) == 1
    assert not graph.has_vertex(2, 3)
    graph.add_keyframe(2, 2, STEP, COV)
    assert graph.num_keyframes(2) == 4
    assert graph.num_pending(2) == 0
    expected = IDENTITY
    for kf in range(1, 4):
        expected = se2_compose(expected, STEP)
        assert graph.dead_reckoning(2)[kf] == pytest.approx(expected)


def test_rejects_invalid_input() -> None:
    graph = PoseGraph()
    with pytest.raises(ValueError):
        graph.add_keyframe(0, -1, STEP, COV)
    with pytest.raises(ValueError):
        graph.add_keyframe(0, 1, (math.nan, 0.0, 0.0), COV)
    with pytest.raises(ValueError):
        graph.add_keyframe(0, 1, STEP, (1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0))
    assert not is_covariance((1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0))
    assert is_covariance(COV)
    with pytest.raises(KeyError):
        graph.dead_reckoning_pose(0, 1)


def test_loop_closures_are_deduplicated_and_built_from_proposals() -> None:
    proposal = LoopClosureProposal("s1", 1, 4, 2, 9, (1.0, 2.0, 0.5))
    edge = LoopClosureEdge.from_proposal(proposal)
    assert (edge.tail, edge.head, edge.transform, edge.covariance) == (
        (1, 4),
        (2, 9),
        (1.0, 2.0, 0.5),
        None,
    )
    graph = PoseGraph()
    assert graph.add_loop_closure(edge)
    assert not graph.add_loop_closure(LoopClosureEdge.from_proposal(proposal))
    assert graph.loop_closures == (edge,)
