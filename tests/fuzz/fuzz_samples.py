"""Valid samples of every wire payload and hypothesis strategies that break them.

The samples belong to a fixed 4-robot dev swarm (``GENESIS``, swarm ``fz``): a signed
transaction and block of robot 1, a head announcement, a signed pose-graph chunk, sync
request and reply, a proposal encoding and one JSON message of each sensor/world type.
``mutated(raw)`` draws a byte-level mutation (bit flips, truncation, insertion, deletion,
slice replacement, version bump, duplication) that always differs from ``raw``;
``json_values`` draws arbitrary JSON-shaped values including huge integers, non-finite floats
and deep nesting, the usual suspects of ``json.loads``-based decoders.
"""

from __future__ import annotations

import json
import math
from typing import Any

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from contracts import LoopClosureProposal
from node import crypto
from node.block import Block
from node.codec import encode_proposal
from node.genesis import make_dev_genesis
from node.ledger import Ledger
from node.messages import (
    ClockTick,
    GroundTruth,
    KeyframeMsg,
    LoopClosureMeasurement,
    ProximityGraph,
    RobotStates,
    SceneObservation,
    encode_message,
)
from node.transaction import Transaction, make_proposal_tx
from node.wire import HeadAnnouncement, PoseGraphChunk, SyncRequest, encode_sync_reply

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
"""Sized for a shared 2-core machine: the whole folder runs in well under a minute."""

SWARM = "fz"
GENESIS = make_dev_genesis(4, swarm=SWARM)
CHAIN = GENESIS.genesis_hash
COV = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 0.0001)

PROPOSAL = LoopClosureProposal(
    scene="scene3",
    sender=1,
    sender_keyframe=17,
    receiver=2,
    receiver_keyframe=40,
    transform=(0.5, -0.25, 0.1),
    covariance=COV,
    sender_pose=(1.0, 2.0, 0.3),
    receiver_pose=(-1.0, 0.5, -0.2),
    descriptor="desc-scene3",
)


def signed_tx(sender: int = 1, nonce: int = 0, proposal: LoopClosureProposal = PROPOSAL) -> bytes:
    """A valid ``PROPOSE_LOOP_CLOSURE`` of ``sender`` (dev key)."""
    p = LoopClosureProposal(
        proposal.scene,
        sender,
        proposal.sender_keyframe + nonce,
        (sender + 1) % GENESIS.n,
        proposal.receiver_keyframe,
        proposal.transform,
        proposal.covariance,
    )
    return make_proposal_tx(GENESIS, crypto.dev_key(sender), sender, nonce, p).encode()


def _first_block() -> Block:
    ledger = Ledger(GENESIS)
    assert ledger.add_transaction(Transaction.decode(signed_tx())) == "accepted"
    block = ledger.build_block(1, crypto.dev_key(1), GENESIS.block_period_ms)
    assert block is not None
    return block


BLOCK = _first_block()
TX = signed_tx()
HEAD = HeadAnnouncement(CHAIN, 1, 1, BLOCK.hash, 2, ((0, 3), (1, 5), (2, 1))).encode()
CHUNK = (
    PoseGraphChunk(CHAIN, 1, 1, (((0.5, 0.0, 0.01), COV), ((0.4, 0.1, -0.02), COV)))
    .signed(crypto.dev_key(1))
    .encode()
)
SYNC_REQUEST = SyncRequest(CHAIN, 1, (Ledger(GENESIS).genesis_block_hash,)).encode()
SYNC_REPLY = encode_sync_reply([BLOCK])

MESSAGES = {
    "clock": encode_message(ClockTick(12.5, 20.0)),
    "proximity": encode_message(ProximityGraph(12.5, ((0, 1), (1, 2), (2, 3)))),
    "keyframe": encode_message(KeyframeMsg(0, 3, 12.5, (1.0, 0.5, 0.1), (0.5, 0.0, 0.01), COV)),
    "scene": encode_message(SceneObservation(0, 3, 12.5, "scene3", "desc-scene3")),
    "loop_closure": encode_message(
        LoopClosureMeasurement(
            12.5,
            "scene3",
            0,
            3,
            1,
            40,
            (0.5, -0.25, 0.1),
            COV,
            (1.0, 2.0, 0.3),
            (-1.0, 0.5, 0.0),
            "d",
        )
    ),
    "ground_truth": encode_message(GroundTruth(12.5, 1, (3.0, 4.0, 0.5), None)),
    "robot_states": encode_message(RobotStates(12.5, ((0, 1.0, 2.0, 0.0), (1, 3.0, 4.0, 1.0)))),
}
CONTROL = json.dumps({"type": "control", "v": 1, "command": "finish"}).encode()

BINARY = {
    "proposal": encode_proposal(PROPOSAL),
    "tx": TX,
    "header": BLOCK.header.encode(),
    "block": BLOCK.encode(),
    "head": HEAD,
    "posegraph": CHUNK,
    "sync_request": SYNC_REQUEST,
    "sync_reply": SYNC_REPLY,
}


@st.composite
def mutated(draw: st.DrawFn, raw: bytes) -> bytes:
    """A byte-level mutation of ``raw`` that differs from it."""
    data = bytearray(raw)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(
            st.sampled_from(
                ["flip", "truncate", "insert", "delete", "replace", "version", "duplicate"]
            )
        )
        pos = draw(st.integers(0, max(0, len(data) - 1)))
        if kind == "flip" and data:
            data[pos] ^= draw(st.integers(1, 255))
        elif kind == "truncate":
            del data[pos:]
        elif kind == "insert":
            data[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "delete":
            del data[pos : pos + draw(st.integers(1, 16))]
        elif kind == "replace":
            chunk = draw(st.binary(min_size=1, max_size=16))
            data[pos : pos + len(chunk)] = chunk
        elif kind == "version" and len(data) > 1:
            data[1] = draw(st.sampled_from([0, 2, 3, 255]))
        elif kind == "duplicate":
            data += data[pos:]
    out = bytes(data)
    return out if out != raw else out + b"\x00"


def _big_ints() -> st.SearchStrategy[int]:
    return st.one_of(
        st.integers(),
        st.sampled_from([2**63, 2**64, -(2**63) - 1, 10**400, -(10**400), 2**32, 65536]),
    )


def _floats() -> st.SearchStrategy[float]:
    return st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -0.0, 5e-324]),
    )


json_scalars = st.one_of(st.none(), st.booleans(), _big_ints(), _floats(), st.text(max_size=40))
json_values: st.SearchStrategy[Any] = st.recursive(
    json_scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=6), st.dictionaries(st.text(max_size=12), inner, max_size=6)
    ),
    max_leaves=30,
)
"""Any JSON-shaped value (``json.dumps`` writes NaN/Infinity as the non-standard tokens)."""


def json_bytes(value: Any) -> bytes:
    """``value`` as JSON bytes; integers beyond Python's str-conversion limit become text."""
    try:
        return json.dumps(value).encode()
    except ValueError:
        return json.dumps(str(value)[:100]).encode()


def _with_literal(doc: dict[str, Any], field: str, literal: str) -> bytes:
    """``doc`` as JSON with ``field`` set to the raw JSON text ``literal``."""
    marker = "\u0000marker\u0000"
    text = json.dumps({**doc, field: marker})
    return text.replace(json.dumps(marker), literal).encode()


@st.composite
def mutated_json(draw: st.DrawFn, raw: bytes) -> bytes:
    """A structural mutation of a JSON message: one field replaced, dropped or added, or a
    hostile document (huge number, deep nesting, wrong version), or a byte-level mutation."""
    doc = json.loads(raw)
    kind = draw(st.sampled_from(["field", "drop", "add", "hostile", "version", "bytes"]))
    if kind == "bytes":
        return draw(mutated(raw))
    if kind == "hostile":
        field = draw(st.sampled_from(sorted(doc)))
        depth = draw(st.sampled_from([3, 1_000, 20_000]))
        return draw(
            st.sampled_from(
                [
                    _with_literal(doc, "v", "9" * 5000),  # beyond int str-conversion limit
                    _with_literal(doc, field, "7" * 400),  # an int beyond the float range
                    _with_literal(doc, field, "1e999"),  # a float that overflows to inf
                    _with_literal(doc, field, "[" * depth + "]" * depth),
                    b"[" * depth + b"]" * depth,
                    b'{"a":' * depth + b"1" + b"}" * depth,
                ]
            )
        )
    if kind == "version":
        doc["v"] = draw(st.sampled_from([0, 2, "1", 1.0, None, True]))
    elif kind == "field":
        field = draw(st.sampled_from(sorted(doc)))
        doc[field] = draw(json_values)
    elif kind == "drop":
        del doc[draw(st.sampled_from(sorted(doc)))]
    else:
        doc[draw(st.text(min_size=1, max_size=8))] = draw(json_values)
    out = json_bytes(doc)
    return out if out != raw else out + b" "
