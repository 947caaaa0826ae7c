"""``NodeRuntime`` on hostile input: never raises, counts every drop by reason, changes nothing.

Every key a node subscribes to (and a few it does not) gets random bytes, byte-level mutations of
a valid payload of that key (the simulator's topics: sealed by its key, ``node.sealed``), hostile
JSON and re-signed structured forgeries. For a payload that
an independent oracle (the decoder, or a fresh ``Ledger``) refuses, exactly one
``dropped:<reason>`` counter grows, with a reason of the key's family, and the ledger head, the
state root and the mempool are untouched. The sync queryable and sync replies get the same
treatment.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest
from fuzz_samples import (
    BINARY,
    BLOCK,
    CHAIN,
    CONTROL,
    COV,
    FUZZ,
    GENESIS,
    MESSAGES,
    PROPOSAL,
    SWARM,
    json_bytes,
    json_values,
    mutated,
    mutated_json,
    signed_tx,
)
from hypothesis import given
from hypothesis import strategies as st

from contracts import LoopClosureProposal
from node import crypto
from node.block import Block, BlockHeader
from node.codec import encode_proposal
from node.errors import DecodeError, Unauthenticated
from node.keys import Keys
from node.ledger import INVALID, ORPHAN, Ledger
from node.mapping.pgo import optimise
from node.messages import ControlCommand, decode_message
from node.runtime import NodeConfig, NodeRuntime
from node.sealed import SealVerifier
from node.transaction import Transaction, TxKind
from node.wire import HeadAnnouncement, PoseGraphChunk, SyncRequest, decode_sync_reply
from tests.sealing import dev_sealer

KEYS = Keys(SWARM)
ME = 0
NOW_MS = 10_000


def fresh_node() -> NodeRuntime:
    config = NodeConfig(robot=ME, proximity_filter=False, pgo_interval_s=1e9)
    return NodeRuntime(config, GENESIS, crypto.dev_key(ME), optimiser=optimise)


def snapshot(node: NodeRuntime) -> tuple[Any, ...]:
    ledger = node.ledger
    return (
        ledger.head,
        ledger.state.state_root(),
        tuple(tx.tx_id for tx in ledger.mempool_transactions()),
    )


def drops(node: NodeRuntime) -> dict[str, int]:
    return {k: v for k, v in node.counters.items() if k.startswith("dropped:")}


def new_drops(before: dict[str, int], after: dict[str, int]) -> dict[str, int]:
    return {k: v - before.get(k, 0) for k, v in after.items() if v != before.get(k, 0)}


FAMILIES = {
    "clock": ("dropped:decode:clock", "dropped:clock_backwards", "dropped:auth:clock:"),
    "proximity": ("dropped:decode:proximity", "dropped:auth:proximity:"),
    "control": ("dropped:decode:control", "dropped:auth:control:"),
    "sensor": ("dropped:decode:sensor", "dropped:sensor:", "dropped:auth:sensor:"),
    "tx": ("dropped:decode:tx", "dropped:tx:"),
    "block": ("dropped:decode:block", "dropped:block:"),
    "head": ("dropped:decode:head", "dropped:head:"),
    "posegraph": ("dropped:decode:posegraph", "dropped:posegraph:"),
}


VERIFIER = SealVerifier(CHAIN, GENESIS.simulator_key or b"")


def oracle_refuses(topic: str, payload: bytes, key: str = "") -> bool:
    """True when the payload must be dropped whatever the node's state (independent check)."""
    try:
        if topic in ("clock", "proximity", "sensor", "control"):
            payload = VERIFIER.body(key, payload)
        if topic in ("clock", "proximity", "sensor"):
            msg = decode_message(payload)
            expected = {"clock": "clock", "proximity": "proximity"}.get(topic)
            return expected is not None and expected != msg.TYPE
        if topic == "control":
            return not isinstance(decode_message(payload), ControlCommand)
        if topic == "head":
            return HeadAnnouncement.decode(payload).chain_id != CHAIN
        if topic == "posegraph":
            chunk = PoseGraphChunk.decode(payload)
            if chunk.owner == ME:
                return False  # a relay of our own chunk: ignored, not an error
            key = GENESIS.public_key(chunk.owner)
            return chunk.chain_id != CHAIN or key is None or not chunk.verify(key)
    except (DecodeError, Unauthenticated, ValueError, RecursionError):
        return True
    return True  # tx and block: every mutation of a signed payload must be refused


def check(node: NodeRuntime, key: str, payload: bytes, topic: str) -> None:
    """Feed one publication and check the invariants (see module docstring)."""
    before, counted = snapshot(node), drops(node)
    node.handle(key, payload)  # must never raise
    if not oracle_refuses(topic, payload, key):
        return
    grown = new_drops(counted, drops(node))
    assert list(grown.values()) == [1], (topic, grown)
    (reason,) = grown
    assert reason.startswith(FAMILIES[topic]), reason
    assert snapshot(node) == before


TOPIC_KEYS = {
    "clock": [KEYS.swarm_topic("clock")],
    "proximity": [KEYS.swarm_topic("proximity")],
    "control": [KEYS.swarm_topic("control")],
    "sensor": [KEYS.robot(ME, "sensor")],
    "tx": [KEYS.robot(r, "tx") for r in (1, 3, 9)],
    "block": [KEYS.robot(r, "block") for r in (1, 2)],
    "head": [KEYS.robot(r, "head") for r in (2, 40000)],
    "posegraph": [KEYS.robot(r, "posegraph") for r in (1, 3)],
}
SEALER = dev_sealer(GENESIS)
SENSOR = KEYS.robot(ME, "sensor")
VALID = {
    "clock": [SEALER.seal_body(KEYS.swarm_topic("clock"), MESSAGES["clock"])],
    "proximity": [SEALER.seal_body(KEYS.swarm_topic("proximity"), MESSAGES["proximity"])],
    "control": [
        SEALER.seal(KEYS.swarm_topic("control"), ControlCommand("finish", 12.5, 1.0)),
        SEALER.seal_body(KEYS.swarm_topic("control"), CONTROL),  # an unknown command, sealed
    ],
    "sensor": [
        SEALER.seal_body(SENSOR, MESSAGES[m]) for m in ("keyframe", "scene", "loop_closure")
    ],
    "tx": [BINARY["tx"]],
    "block": [BINARY["block"]],
    "head": [BINARY["head"]],
    "posegraph": [BINARY["posegraph"]],
}
JSON_TOPICS = ("clock", "proximity", "control", "sensor")


def test_every_subscription_is_covered() -> None:
    subscribed = fresh_node().subscriptions()
    for expr in subscribed:
        topic = expr.rsplit("/", 1)[1]
        assert topic in TOPIC_KEYS, expr


@pytest.mark.parametrize("topic", sorted(TOPIC_KEYS))
@FUZZ
@given(data=st.data())
def test_hostile_payloads_on_every_key(topic: str, data: st.DataObject) -> None:
    node = fresh_node()
    key = data.draw(st.sampled_from(TOPIC_KEYS[topic]))
    valid = data.draw(st.sampled_from(VALID[topic]))
    strategies = [st.binary(max_size=300), mutated(valid)]
    if topic in JSON_TOPICS:
        strategies += [mutated_json(valid), json_values.map(json_bytes)]
    payload = data.draw(st.one_of(*strategies))
    check(node, key, payload, topic)


@pytest.mark.parametrize("topic", sorted(TOPIC_KEYS))
def test_oversized_and_wrong_version_payloads(topic: str) -> None:
    node = fresh_node()
    key = TOPIC_KEYS[topic][0]
    valid = VALID[topic][0]
    oversized = valid + b" " * (9 << 20) if topic in JSON_TOPICS else valid + bytes(9 << 20)
    if topic in JSON_TOPICS and topic != "control":
        wrong_version = valid.replace(b'"v":1', b'"v":2')
    else:
        wrong_version = valid[:1] + b"\x02" + valid[2:]
    for payload in (oversized, wrong_version, b"", valid[: len(valid) // 2]):
        check(node, key, payload, topic)


@FUZZ
@given(
    key=st.one_of(
        st.text(max_size=60),
        st.sampled_from(
            [
                "bftslam/other/robot/1/tx",
                f"bftslam/{SWARM}/robot/x/tx",
                f"bftslam/{SWARM}/robot/123456/tx",
                f"bftslam/{SWARM}/robot/1/bogus",
                f"bftslam/{SWARM}/robot/1",
                f"bftslam/{SWARM}/nothing",
            ]
        ),
    ),
    payload=st.binary(max_size=64),
)
def test_unknown_keys_are_counted(key: str, payload: bytes) -> None:
    node = fresh_node()
    if KEYS.parse(key) is not None:
        return
    before, counted = snapshot(node), drops(node)
    node.handle(key, payload)
    assert new_drops(counted, drops(node)) == {"dropped:unknown_key": 1}
    assert snapshot(node) == before


def test_other_robot_sensor_and_groundtruth_change_nothing() -> None:
    node = fresh_node()
    before = snapshot(node)
    node.handle(KEYS.robot(2, "sensor"), MESSAGES["loop_closure"])
    node.handle(KEYS.swarm_topic("groundtruth"), b"\xff garbage")
    node.handle(KEYS.swarm_topic("run"), b"{")
    assert snapshot(node) == before
    assert drops(node) == {"dropped:unexpected_topic:sensor": 1}


# -- structured forgeries, judged by a fresh ledger ----------------------------------------------


@st.composite
def resigned_blocks(draw: st.DrawFn) -> Block:
    """``BLOCK`` with random header fields, re-signed by a real authority key."""
    h = BLOCK.header
    changes: dict[str, Any] = {}
    for name, strategy in (
        ("height", st.sampled_from([0, 1, 2, 2**64 - 1])),
        ("parent_hash", st.sampled_from([h.parent_hash, bytes(32), BLOCK.hash])),
        ("timestamp_ms", st.sampled_from([0, 4_999, 5_000, NOW_MS + 5_000, 2**64 - 1])),
        ("difficulty", st.sampled_from([0, 1, 2, 255])),
        ("tx_root", st.sampled_from([h.tx_root, bytes(32)])),
        ("state_root", st.sampled_from([h.state_root, bytes(32)])),
        ("chain_id", st.sampled_from([h.chain_id, bytes(32)])),
    ):
        if draw(st.booleans()):
            changes[name] = draw(strategy)
    signer = draw(st.sampled_from([0, 1, 2, 3, 7]))
    changes["signer"] = signer
    header = dataclasses.replace(h, **changes, signature=bytes(64))
    key_of = draw(st.sampled_from([signer, (signer + 1) % 4]))
    signed = header.signed(crypto.dev_key(key_of))
    txs = draw(
        st.sampled_from(
            [BLOCK.transactions, (), BLOCK.transactions * 2, (Transaction.decode(signed_tx(2)),)]
        )
    )
    return Block(signed, txs)


@FUZZ
@given(block=resigned_blocks(), relay=st.sampled_from([1, 2, 3]))
def test_resigned_blocks_are_judged_like_a_fresh_ledger(block: Block, relay: int) -> None:
    node = fresh_node()
    node.now = NOW_MS / 1000.0
    verdict = Ledger(GENESIS).import_block(block, NOW_MS)
    before, counted = snapshot(node), drops(node)
    node.handle(KEYS.robot(relay, "block"), block.encode())
    grown = new_drops(counted, drops(node))
    if verdict.status == INVALID:
        assert grown == {f"dropped:block:{verdict.reason}": 1}
        assert snapshot(node) == before
    elif verdict.status == ORPHAN:
        assert grown == {} and node.counters["block_orphan"] == 1
        assert snapshot(node) == before
    else:
        assert grown == {} and node.ledger.head.hash == block.hash


@st.composite
def structured_txs(draw: st.DrawFn) -> Transaction:
    """Transactions with random fields, signed by a real, a wrong or an unknown key."""
    sender = draw(st.sampled_from([1, 2, 3, 0, 9]))
    proposal = LoopClosureProposal(
        scene=draw(st.sampled_from(["s", "scene3", "x" * 64])),
        sender=draw(st.sampled_from([sender, (sender + 1) % 4])),
        sender_keyframe=draw(st.integers(0, 2**32 - 1)),
        receiver=draw(st.sampled_from([0, 1, 2, 3, 9, sender])),
        receiver_keyframe=draw(st.integers(0, 2**32 - 1)),
        transform=draw(st.tuples(*[st.floats(-1e6, 1e6)] * 3)),
        covariance=draw(st.sampled_from([None, COV])),
    )
    payload = draw(
        st.sampled_from([encode_proposal(proposal), b"", encode_proposal(PROPOSAL)[:-1]])
    )
    tx = Transaction(
        TxKind.PROPOSE_LOOP_CLOSURE,
        draw(st.sampled_from([CHAIN, bytes(32)])),
        sender,
        draw(st.sampled_from([0, 1, 64, 65, 2**64 - 1])),
        payload,
    )
    signer_key = draw(st.sampled_from([sender, (sender + 2) % 4]))
    return tx.signed(crypto.dev_key(signer_key))


@FUZZ
@given(tx=structured_txs())
def test_structured_transactions_are_judged_like_a_fresh_ledger(tx: Transaction) -> None:
    node = fresh_node()
    verdict = Ledger(GENESIS).add_transaction(tx)
    before, counted = snapshot(node), drops(node)
    node.handle(KEYS.robot(2, "tx"), tx.encode())
    grown = new_drops(counted, drops(node))
    if verdict == "accepted":
        assert grown == {} and node.ledger.in_mempool(tx.tx_id)
    else:
        assert grown == {f"dropped:tx:{verdict}": 1}
        assert snapshot(node) == before


# -- sync queryable and sync replies -------------------------------------------------------------


@FUZZ
@given(
    payload=st.one_of(st.binary(max_size=300), mutated(BINARY["sync_reply"])),
    tag=st.sampled_from(["sync:1", "sync:2", "sync:x", "other:1", ""]),
)
def test_hostile_sync_replies(payload: bytes, tag: str) -> None:
    node = fresh_node()
    before, counted = snapshot(node), drops(node)
    node.handle_reply(tag, payload)
    node.handle_reply_done(tag)
    if tag not in ("sync:1", "sync:2"):
        assert new_drops(counted, drops(node)) == {"dropped:reply:unknown_tag": 1}
        return
    try:
        blocks = decode_sync_reply(payload, GENESIS.max_block_txs, GENESIS.max_tx_bytes)
    except DecodeError:
        assert new_drops(counted, drops(node)) == {"dropped:decode:sync_reply": 1}
        assert snapshot(node) == before
        return
    for block in blocks:  # whatever decodes is judged block by block by the ledger
        assert isinstance(block, Block)


@FUZZ
@given(payload=st.one_of(st.binary(max_size=300), mutated(BINARY["sync_request"])))
def test_hostile_sync_requests(payload: bytes) -> None:
    node = fresh_node()
    before, counted = snapshot(node), drops(node)
    replies = node.handle_query(KEYS.robot(ME, "chain"), payload)
    try:
        request = SyncRequest.decode(payload)
    except DecodeError:
        assert replies == []
        assert new_drops(counted, drops(node)) == {"dropped:decode:sync_request": 1}
    else:
        if request.chain_id != CHAIN:
            assert new_drops(counted, drops(node)) == {"dropped:query:wrong_chain": 1}
    assert snapshot(node) == before
    assert node.handle_query(KEYS.robot(ME, "state"), payload)  # the status ignores the payload


def test_query_on_foreign_keys_is_counted() -> None:
    node = fresh_node()
    assert node.handle_query(KEYS.robot(1, "chain"), BINARY["sync_request"]) == []
    assert node.handle_query("elsewhere", b"") == []
    assert drops(node) == {"dropped:query:unknown_key": 2}


def test_header_type_is_not_a_block() -> None:
    node = fresh_node()
    node.handle(KEYS.robot(1, "block"), BLOCK.header.encode())
    assert drops(node) == {"dropped:decode:block": 1}
    assert isinstance(BlockHeader.decode(BLOCK.header.encode()), BlockHeader)
