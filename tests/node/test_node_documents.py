"""The typed documents: each is its own parser, encoder and JSON Schema (``node.jsondoc``)."""

from __future__ import annotations

import json

import jsonschema
import pytest

from node.documents import Estimate, Head, LoopClosureRecord, NodeStatus, RunInfo
from node.errors import DecodeError
from runfiles.summary import ApeSummary


def status(full: bool = True) -> NodeStatus:
    record = LoopClosureRecord(
        index=0,
        scene="s1",
        sender=0,
        sender_keyframe=5,
        receiver=1,
        receiver_keyframe=6,
        transform=(0.5, -0.25, 0.125),
        status="validated",
        security_level=2,
        robot_sets=((0, 1, 2),),
        tx_id="ab" * 32,
        block_height=3,
        validated_height=4,
        validated_t=9.5,
    )
    return NodeStatus(
        robot=0,
        t=20.0,
        full=full,
        mode="secured",
        head=Head(height=7, hash="cd" * 32, total_difficulty=14),
        state_root="ef" * 32,
        balances={0: 302, 1: 290},
        reputation={0: 3, 1: 0},
        neighbours=(1,),
        counters={"bad_signature": 2},
        pose_graph={0: 20, 1: 18},
        loop_closures=(record,) if full else None,
    )


ESTIMATE = Estimate(
    robot=0,
    t=19.0,
    mode="secured",
    anchor=0,
    poses={0: ((0, 0.0, 0.0, 0.0), (1, 0.5, 0.0, 0.1)), 1: ((0, 1.0, 2.0, -0.3),)},
    included=(0, 1),
    loop_closures=((0, 1, 1, 0, 0.5, 2.0, -0.4),),
    final=True,
)
RUN = RunInfo(swarm="lab", robots=4, byzantine=(3,), attack="constant", mode="secured", seed=7)


@pytest.mark.parametrize("doc", [status(True), status(False), ESTIMATE, RUN], ids=repr)
def test_a_document_survives_its_json_and_matches_its_schema(doc):
    text = json.dumps(doc.to_json())
    back = type(doc).from_json(json.loads(text))
    assert back == doc
    jsonschema.validate(json.loads(text), type(doc).json_schema())


def test_the_status_shape_has_paths_a_viewer_reaches():
    data = status(False).to_json()
    assert list(data)[:4] == ["type", "v", "robot", "t"]
    assert data["v"] == 2
    assert data["balances"] == [{"robot": 0, "balance": 302}, {"robot": 1, "balance": 290}]
    assert data["counters"] == [{"name": "bad_signature", "count": 2}]
    assert data["head"] == {"height": 7, "hash": "cd" * 32, "total_difficulty": 14}
    assert "loop_closures" not in data  # only a full status lists the records
    assert "attack" not in data  # null fields are left out
    record = status(True).to_json()["loop_closures"][0]
    assert record["robot_sets"] == [{"robots": [0, 1, 2]}]
    assert "reason" not in record


def test_the_estimate_poses_are_arrays_of_objects():
    data = ESTIMATE.to_json()
    assert data["poses"][0] == {
        "robot": 0,
        "poses": [
            {"keyframe": 0, "x": 0.0, "y": 0.0, "theta": 0.0},
            {"keyframe": 1, "x": 0.5, "y": 0.0, "theta": 0.1},
        ],
    }
    assert data["loop_closures"][0]["dtheta"] == -0.4
    kf, x, _y, _theta = Estimate.from_json(data).poses[0][1]  # rows are named tuples
    assert (kf, x) == (1, 0.5)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"type": "estimate"}, "type must be 'status'"),
        ({"head": {"height": -1, "hash": "00", "total_difficulty": 0}}, "must be >= 0"),
        ({"balances": [{"robot": "x", "balance": 1}]}, "must be an integer"),
        ({"balances": [{"robot": 1, "balance": 1}, {"robot": 1, "balance": 2}]}, "robot 1 twice"),
        ({"t": float("inf")}, "must be finite"),
        ({"full": 1}, "must be true or false"),
        ({"robot": True}, "must be an integer"),
    ],
)
def test_a_bad_status_is_refused_with_one_line(change, reason):
    data = status(False).to_json() | change
    with pytest.raises(DecodeError, match=reason) as info:
        NodeStatus.from_json(data)
    assert "\n" not in str(info.value)


def test_a_bad_loop_closure_status_is_refused():
    data = status(True).to_json()
    data["loop_closures"][0]["status"] = "maybe"
    with pytest.raises(DecodeError, match="must be one of pending, validated, refused"):
        NodeStatus.from_json(data)
    assert NodeStatus.json_schema()["properties"]["loop_closures"]["type"] == "array"


def test_unknown_fields_are_ignored_and_missing_ones_named():
    data = ESTIMATE.to_json() | {"newer": 1}
    assert Estimate.from_json(data) == ESTIMATE
    del data["poses"]
    with pytest.raises(DecodeError, match="missing field poses"):
        Estimate.from_json(data)


def test_the_summary_sections_have_no_tag():
    empty = ApeSummary.empty().to_json()
    assert empty == {k: None for k in ("rmse", "mean", "median", "std", "min", "max")} | {
        "count": 0
    }
