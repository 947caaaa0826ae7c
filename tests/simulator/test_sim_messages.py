"""Round trips and decode rejections of the sensor/world messages (node.messages)."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contracts import LoopClosureProposal
from contracts.se2 import Matrix3
from node.errors import DecodeError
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

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
times = st.floats(min_value=0.0, max_value=1e6, allow_nan=False)
angles = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False)
poses = st.tuples(finite, finite, angles)
robots = st.integers(0, 0xFFFF)
keyframes = st.integers(0, 0xFFFFFFFF)
scenes = st.text(min_size=1, max_size=64)
descriptors = st.text(max_size=128)


@st.composite
def covariances(draw: st.DrawFn, min_diagonal: float = 0.0) -> Matrix3:
    d = [draw(st.floats(min_diagonal, 1e3)) for _ in range(3)]
    xy, xt, yt = (draw(finite) for _ in range(3))
    return (d[0], xy, xt, xy, d[1], yt, xt, yt, d[2])


@st.composite
def proximity(draw: st.DrawFn) -> ProximityGraph:
    pairs = draw(st.sets(st.tuples(st.integers(0, 20), st.integers(0, 20)), max_size=30))
    edges = tuple(sorted((min(p), max(p)) for p in pairs if p[0] != p[1]))
    return ProximityGraph(draw(times), tuple(sorted(set(edges))))


@st.composite
def loop_closures(draw: st.DrawFn) -> LoopClosureMeasurement:
    sender = draw(robots)
    receiver = draw(robots.filter(lambda r: r != sender))
    return LoopClosureMeasurement(
        draw(times),
        draw(scenes),
        sender,
        draw(keyframes),
        receiver,
        draw(keyframes),
        draw(poses),
        draw(covariances(1e-9)),
        draw(poses),
        draw(poses),
        draw(descriptors),
    )


@st.composite
def robot_states(draw: st.DrawFn) -> RobotStates:
    ids = sorted(draw(st.sets(robots, max_size=10)))
    return RobotStates(draw(times), tuple((i, *draw(poses)) for i in ids))


messages: st.SearchStrategy[Message] = st.one_of(
    st.builds(ClockTick, times, st.floats(min_value=1e-3, max_value=1e3)),
    proximity(),
    st.builds(KeyframeMsg, robots, keyframes, times, poses, poses, covariances()),
    st.builds(SceneObservation, robots, keyframes, times, scenes, descriptors),
    loop_closures(),
    st.builds(GroundTruth, times, robots, poses, st.none() | keyframes),
    robot_states(),
)


@settings(max_examples=300, deadline=None)
@given(messages)
def test_round_trip_is_exact(msg: Message) -> None:
    data = encode_message(msg)
    assert decode_message(data) == msg
    assert type(msg).from_json(msg.to_json()) == msg
    body = json.loads(data)
    assert body["type"] == msg.TYPE and body["v"] == 1
    assert data == json.dumps(body, separators=(",", ":")).encode()


@settings(max_examples=100, deadline=None)
@given(loop_closures())
def test_to_proposal_is_a_valid_contract_proposal(msg: LoopClosureMeasurement) -> None:
    proposal = msg.to_proposal().validated()
    assert isinstance(proposal, LoopClosureProposal)
    assert proposal.tail == (msg.sender, msg.sender_keyframe)
    assert proposal.head == (msg.receiver, msg.receiver_keyframe)
    assert proposal.transform == msg.transform and proposal.covariance == msg.covariance


def _keyframe_json() -> dict[str, Any]:
    msg = KeyframeMsg(
        1, 2, 3.0, (0.0, 0.0, 0.0), (0.5, 0.0, 0.1), (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0)
    )
    return {"type": "keyframe", "v": 1, **msg.to_json()}


def _bytes(obj: Any) -> bytes:
    return json.dumps(obj).encode()


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        (b"x" * 70000, "exceeds the limit"),
        (b"{not json", "bad JSON"),
        (b"\xff\xfe", "bad JSON"),
        (b"[" * 5000 + b"]" * 5000, "bad JSON"),
        (b"[1, 2]", "JSON object"),
        (b'{"type": "keyframe", "v": 1, "t": NaN}', "non-finite"),
        (_bytes({"type": "teleport", "v": 1}), "unknown message type"),
        (_bytes({"v": 1, "t": 0.0, "speed": 1.0}), "unknown message type"),
        (_bytes({"type": "clock", "v": 2, "t": 0.0, "speed": 1.0}), "unsupported version"),
        (_bytes({"type": "clock", "v": True, "t": 0.0, "speed": 1.0}), "unsupported version"),
        (_bytes({"type": "clock", "v": 1, "t": 0.0}), "missing field"),
        (_bytes({"type": "clock", "v": 1, "t": 0.0, "speed": 1.0, "x": 1}), "unknown field"),
        (_bytes({"type": "clock", "v": 1, "t": -1.0, "speed": 1.0}), "t must be in [0,"),
        (_bytes({"type": "clock", "v": 1, "t": 0.0, "speed": 0}), "speed must be > 0"),
        (_bytes({"type": "clock", "v": 1, "t": "0", "speed": 1}), "t must be a number"),
        (_bytes({"type": "clock", "v": 1, "t": 1e400, "speed": 1}), "non-finite"),
        (_bytes({"type": "proximity", "v": 1, "t": 0.0, "edges": [{"i": 2, "j": 1}]}), "i < j"),
        (
            _bytes(
                {
                    "type": "proximity",
                    "v": 1,
                    "t": 0.0,
                    "edges": [{"i": 0, "j": 2}, {"i": 0, "j": 1}],
                }
            ),
            "sorted",
        ),
        (
            _bytes(
                {
                    "type": "proximity",
                    "v": 1,
                    "t": 0.0,
                    "edges": [{"i": 0, "j": 1}, {"i": 0, "j": 1}],
                }
            ),
            "unique",
        ),
        (
            _bytes({"type": "proximity", "v": 1, "t": 0.0, "edges": [{"i": 0, "j": True}]}),
            "robot ids",
        ),
        (_bytes({**_keyframe_json(), "robot": -1}), "robot must be an integer"),
        (_bytes({**_keyframe_json(), "keyframe": 2**32}), "keyframe must be an integer"),
        (_bytes({**_keyframe_json(), "pose": [0, 0]}), "pose must be a list of 3"),
        (_bytes({**_keyframe_json(), "pose": [0, 0, 4.0]}), "theta"),
        (_bytes({**_keyframe_json(), "covariance": [1] * 8}), "list of 9"),
        (_bytes({**_keyframe_json(), "covariance": [1, 2, 0, 0, 1, 0, 0, 0, 1]}), "symmetric"),
        (_bytes({**_keyframe_json(), "covariance": [-1, 0, 0, 0, 1, 0, 0, 0, 1]}), "diagonal"),
        (
            _bytes({"type": "scene", "v": 1, "robot": 0, "keyframe": 0, "t": 0, "scene": ""}),
            "missing field",
        ),
        (
            _bytes(
                {
                    "type": "scene",
                    "v": 1,
                    "robot": 0,
                    "keyframe": 0,
                    "t": 0,
                    "scene": "",
                    "descriptor": "d",
                }
            ),
            "scene must be a string",
        ),
        (
            _bytes({"type": "ground_truth", "v": 1, "t": 0, "robot": 0}),
            "missing field",
        ),
        (
            _bytes(
                {
                    "type": "robot_states",
                    "v": 1,
                    "t": 0,
                    "poses": [
                        {"robot": 1, "x": 0, "y": 0, "theta": 0},
                        {"robot": 0, "x": 0, "y": 0, "theta": 0},
                    ],
                }
            ),
            "sorted",
        ),
    ],
)
def test_decode_rejects(data: bytes, fragment: str) -> None:
    with pytest.raises(DecodeError) as info:
        decode_message(data)
    text = str(info.value)
    assert fragment in text
    assert "\n" not in text


def test_loop_closure_needs_a_positive_diagonal() -> None:
    lc = LoopClosureMeasurement(
        1.0, "s", 1, 2, 3, 4, (0.0, 0.0, 0.0), (0.0,) * 9, (0.0,) * 3, (0.0,) * 3, "d"
    )
    with pytest.raises(DecodeError, match="positive diagonal"):
        decode_message(encode_message(lc))


def test_loop_closure_rejects_self_loop() -> None:
    lc = LoopClosureMeasurement(
        1.0, "s", 1, 2, 3, 4, (0.0, 0.0, 0.0), (1.0,) * 9, (0.0,) * 3, (0.0,) * 3, "d"
    )
    body = {"type": "loop_closure", "v": 1, **lc.to_json(), "receiver": 1}
    with pytest.raises(DecodeError, match="differ"):
        decode_message(_bytes(body))


def test_max_size_is_configurable() -> None:
    data = encode_message(ClockTick(1.0, 1.0))
    assert decode_message(data, max_size=len(data)) == ClockTick(1.0, 1.0)
    with pytest.raises(DecodeError):
        decode_message(data, max_size=len(data) - 1)


def test_integers_are_accepted_for_floats() -> None:
    msg = decode_message(b'{"type":"clock","v":1,"t":3,"speed":1}')
    assert msg == ClockTick(3.0, 1.0) and isinstance(msg.t, float)
