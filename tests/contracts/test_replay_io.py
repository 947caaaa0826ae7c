"""``bftslam.commands.replay_io``: the fast reader means what the line-by-line reader means, and the
streamed output is ``json.dumps``'s bytes."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bftslam.commands import replay_io
from bftslam.commands.contract import replay
from bftslam.commands.replay_io import _decode_exact, _decode_fast, read_proposals, write_outcome
from bftslam.errors import CliError
from bftslam.workloads import random_meetings
from contracts import ContractParams, LoopClosureProposal

GOOD = {
    "scene": "s1",
    "sender": 1,
    "sender_keyframe": 2,
    "receiver": 3,
    "receiver_keyframe": 4,
    "transform": [0.5, -0.25, 0.1],
}
COV = [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.001]]


def bits(proposals: list[LoopClosureProposal]) -> list[tuple[Any, ...]]:
    """Every field, floats as their IEEE bits (so -0.0 and 0.0 differ)."""

    def norm(value: Any) -> Any:
        if isinstance(value, float):
            return struct.pack("<d", value)
        if isinstance(value, tuple):
            return tuple(norm(v) for v in value)
        return (type(value).__name__, value)

    return [
        tuple(norm(getattr(p, f)) for f in LoopClosureProposal.__dataclass_fields__)
        for p in proposals
    ]


def exact(data: bytes) -> list[LoopClosureProposal] | str:
    try:
        return _decode_exact(data, "in.jsonl")
    except CliError as exc:
        return str(exc)


def assert_same_meaning(data: bytes) -> None:
    """The fast path either agrees with the exact one bit for bit or hands over to it."""
    fast = _decode_fast(data)
    reference = exact(data)
    if fast is not None:
        assert not isinstance(reference, str), reference
        assert bits(fast) == bits(reference)


def line(**changes: Any) -> bytes:
    doc = {**GOOD, **changes}
    return json.dumps({k: v for k, v in doc.items() if v is not DROP}).encode() + b"\n"


DROP = object()

EDGE_LINES = [
    line(),
    line(covariance=COV, sender_pose=[1.0, 2.0, 3.0], receiver_pose=[0, 0, 0], descriptor="d"),
    line(transform=[-0, 0, 1]),
    line(transform=[-0.0, 5e-324, 1e-400]),
    line(transform=[9007199254740993, 123456789012345678901234567890, 1.7976931348623157e308]),
    line(transform=[1e999, 0, 0]),
    line(transform=[float("nan"), 0, 0]),
    line(transform=[True, 0, 0]),
    line(transform=[0, 0]),
    line(transform=None),
    line(transform="abc"),
    line(sender=True),
    line(sender=1.0),
    line(sender=-1),
    line(sender=0xFFFF),
    line(sender=0x10000),
    line(sender_keyframe=0xFFFFFFFF),
    line(sender_keyframe=0x100000000),
    line(receiver=10**400),
    line(scene=""),
    line(scene="x" * 64),
    line(scene="x" * 65),
    line(scene="\U0001f600" * 64),
    line(scene="\U0001f600" * 65),
    line(scene="\ud800"),
    line(scene=7),
    line(descriptor="d" * 128),
    line(descriptor="d" * 129),
    line(descriptor=None, covariance=None, sender_pose=None),
    line(covariance=[[0.01, 1e-12, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.001]]),
    line(covariance=[[0.01, 1e-3, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.001]]),
    line(covariance=[[0.0, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.001]]),
    line(covariance=[[0.01, 0.0, 0.0], [0.0, -0.01, 0.0], [0.0, 0.0, 0.001]]),
    line(covariance=[0.01] * 9),
    line(covariance=[[0.01, 0, 0], [0, 0.01, 0]]),
    line(extra=1),
    line(scene=DROP),
    line(type="proposal"),
    line(type="odometry"),
    line(type=3),
    b"[1, 2, 3]\n",
    b"null\n",
    b"{broken\n",
    b"   \n",
    b"\n\n",
    b"\x0c\n",
    b"\xef\xbb\xbf" + line(),
    b"\xff\xfe\n",
    line().rstrip(b"\n"),
    line().replace(b"\n", b"\r\n"),
    line().replace(b"\n", b"\r"),
    b'{"scene": "s1", "scene": "s2"' + line()[1:],
    b"[" * 10_000 + b"\n",
]


@pytest.mark.parametrize("text", EDGE_LINES, ids=range(len(EDGE_LINES)))
def test_every_edge_line_means_the_same_on_both_paths(text: bytes) -> None:
    assert_same_meaning(text)
    assert_same_meaning(line() + text + line(sender=2))


@pytest.mark.parametrize(
    "text",
    [line(transform=[1e999, 0, 0]), line(sender=0x10000), line(extra=1), line(type="odometry")],
)
def test_refused_lines_are_the_exact_readers_errors(tmp_path: Path, text: bytes) -> None:
    path = tmp_path / "in.jsonl"
    path.write_bytes(line() + text)
    with pytest.raises(CliError) as raised:
        read_proposals(str(path))
    assert str(raised.value) == exact(line() + text).replace("in.jsonl", str(path))
    assert ": line 2: " in str(raised.value)


def test_unknown_line_types_are_named() -> None:
    message = exact(line() + line(type="odometry"))
    assert message == "in.jsonl: line 2: unknown line type 'odometry' (known: proposal)"


def test_a_typed_proposal_line_is_a_proposal() -> None:
    typed = _decode_fast(line(type="proposal"))
    assert typed is not None and bits(typed) == bits(exact(line()))  # type: ignore[arg-type]


numbers = st.floats(allow_nan=False, allow_infinity=False) | st.integers(-(2**70), 2**70)
triples = st.lists(numbers, min_size=3, max_size=3)


@st.composite
def proposal_lines(draw: st.DrawFn) -> bytes:
    doc: dict[str, Any] = {
        "scene": draw(st.text(min_size=1, max_size=64)),
        "sender": draw(st.integers(0, 0xFFFF)),
        "sender_keyframe": draw(st.integers(0, 0xFFFFFFFF)),
        "receiver": draw(st.integers(0, 0xFFFF)),
        "receiver_keyframe": draw(st.integers(0, 0xFFFFFFFF)),
        "transform": draw(triples),
    }
    if draw(st.booleans()):
        d = draw(st.lists(st.floats(1e-12, 1e3), min_size=3, max_size=3))
        off = draw(st.floats(-1.0, 1.0))
        doc["covariance"] = [[d[0], off, 0.0], [off, d[1], 0.0], [0.0, 0.0, d[2]]]
    for key in ("sender_pose", "receiver_pose"):
        if draw(st.booleans()):
            doc[key] = draw(triples)
    if draw(st.booleans()):
        doc["descriptor"] = draw(st.text(max_size=128))
    return json.dumps(doc, ensure_ascii=draw(st.booleans())).encode() + b"\n"


@settings(max_examples=150, deadline=None)
@given(st.lists(proposal_lines(), max_size=8))
def test_valid_streams_take_the_fast_path_with_the_same_proposals(lines: list[bytes]) -> None:
    data = b"".join(lines)
    fast = _decode_fast(data)
    reference = exact(data)
    if isinstance(reference, str):  # e.g. a lone surrogate, or floats off a float's range
        assert fast is None
    else:
        assert fast is not None and bits(fast) == bits(reference)


def test_a_dense_stream_reads_alike_and_prints_json_dumps_bytes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(replay_io, "CHUNK", 7)  # many pieces, the last one short
    proposals = random_meetings(3000, robots=16, scenes=40, seed=4)
    path = tmp_path / "in.jsonl"
    path.write_text("".join(json.dumps(p.to_dict()) + "\n" for p in proposals))
    read = read_proposals(str(path))
    assert bits(read) == bits(proposals)
    result = replay(read, ContractParams())
    out = tmp_path / "out.json"
    with out.open("wb") as fh:
        write_outcome(result, fh)
    assert out.read_bytes() == (json.dumps(result, separators=(",", ":")) + "\n").encode()
    assert len(result["loop_closures"]) % 7 and result["triangles"]


def test_an_empty_outcome_prints_json_dumps_bytes(tmp_path: Path) -> None:
    result = replay([], ContractParams())
    out = tmp_path / "out.json"
    with out.open("wb") as fh:
        write_outcome(result, fh)
    assert out.read_bytes() == (json.dumps(result, separators=(",", ":")) + "\n").encode()
