"""Issue 12: a dashboard given the genesis uses only what it can check, and bounds its state.

A status is used only when its head is a verified block or the genesis; live blocks must carry
the genesis's chain id and a valid signature of one of its robots; robot ids outside the
genesis (or, without one, beyond ``MAX_ROBOTS``) keep no state. Each is counted.
"""

from __future__ import annotations

import json
from dataclasses import replace

from fastapi.testclient import TestClient

from dashboard.app import create_app
from dashboard.ingest import MAX_ROBOTS
from dashboard.read_model import ReadModel
from node import crypto
from node.block import Block
from node.documents import Head, NodeStatus
from node.genesis import make_dev_genesis
from node.keys import Keys
from node.ledger import Ledger

GENESIS = make_dev_genesis(4, swarm="lab")
KEYS = Keys("lab")
FAKE_HEIGHT = 10**18


def signed_block(signer: int = 1) -> Block:
    """Block 1 of the dev genesis, signed by ``signer``."""
    ledger = Ledger(GENESIS)
    t = ledger.head.timestamp_ms + GENESIS.block_period_ms * 10
    block = ledger.build_block(signer, crypto.dev_key(signer), t)
    assert block is not None
    return block


def status(robot: int, height: int, head_hash: str) -> NodeStatus:
    return NodeStatus(
        robot=robot,
        t=5.0,
        full=False,
        mode="secured",
        head=Head(height=height, hash=head_hash, total_difficulty=height * 2),
        state_root="00" * 32,
        reputation={0: 1, 1: 1, 2: 1, 3: 1},
    )


def publish_status(model: ReadModel, doc: NodeStatus) -> None:
    model.ingest(KEYS.robot(doc.robot, "status"), json.dumps(doc.to_json()).encode(), wall=1.0)


def test_a_fake_status_far_ahead_never_becomes_the_default_node():
    model = ReadModel(genesis=GENESIS)
    block = signed_block()
    model.ingest(KEYS.robot(1, "block"), block.encode(), wall=1.0)
    publish_status(model, status(0, 1, block.hash.hex()))
    publish_status(model, status(3, FAKE_HEIGHT, "ff" * 32))  # an outsider's forgery
    assert model.drops() == {"status:unbacked_head": 1}
    assert model.node(3) is not None and model.node(3).status is None
    client = TestClient(create_app(model))
    for path in ("/api/reputation", "/api/map"):
        reply = client.get(path)
        assert reply.status_code == 200, reply.text
        assert reply.json()["node"] == 0


def test_without_a_genesis_the_fake_status_wins_as_before():
    """What the genesis changes: the same forgery, unchecked, becomes the default node."""
    model = ReadModel("lab")
    publish_status(model, status(0, 1, "aa" * 32))
    publish_status(model, status(3, FAKE_HEIGHT, "ff" * 32))
    assert TestClient(create_app(model)).get("/api/reputation").json()["node"] == 3


def test_a_status_at_the_genesis_head_is_backed():
    model = ReadModel(genesis=GENESIS)
    publish_status(model, status(2, 0, Ledger(GENESIS).head.hash.hex()))
    assert model.drops() == {}
    assert model.node(2).status is not None


def test_forged_blocks_are_dropped_by_reason():
    model = ReadModel(genesis=GENESIS)
    block = signed_block()
    other = make_dev_genesis(4, swarm="elsewhere")
    ledger = Ledger(other)
    foreign = ledger.build_block(1, crypto.dev_key(1), ledger.head.timestamp_ms + 10**6)
    assert foreign is not None
    tampered = Block(replace(block.header, state_root=b"\x01" * 32), block.transactions)
    outsider = Block(block.header.signed(crypto.dev_key(9)), block.transactions)
    for forged in (foreign, tampered, outsider):
        model.ingest(KEYS.robot(1, "block"), forged.encode(), wall=1.0)
    assert model.drops() == {
        "block:wrong_chain": 1,
        "block:bad_signature": 2,  # the outsider's key is not robot 1's
    }
    assert model.blocks(1).blocks == []
    model.ingest(KEYS.robot(1, "block"), block.encode(), wall=1.0)
    assert [b.hash for b in model.blocks(1).blocks] == [block.hash.hex()]


def test_robots_outside_the_genesis_keep_no_state():
    model = ReadModel(genesis=GENESIS)
    for robot in (4, 99, 65000):
        publish_status(model, status(robot, 0, "00" * 32))
        model.ingest(KEYS.robot(robot, "posegraph"), b"\x00", wall=1.0)
    assert model.node_ids() == []
    assert model.drops() == {"unknown_robot": 6}


def test_without_a_genesis_robot_ids_are_bounded():
    model = ReadModel("lab")
    for robot in range(MAX_ROBOTS + 50):
        model.ingest(KEYS.robot(robot, "posegraph"), b"\x00", wall=1.0)
    assert len(model.node_ids()) == MAX_ROBOTS
    assert model.drops() == {"unknown_robot": 50}
