"""A node down for 300 simulated seconds gets its map back: neighbours relay every robot's old
pose-graph chunks to it (not only the newest), and it fetches the keyframes its sensor published
while it was down from the sensor's log (or, with no log to ask, bridges them from its dead
reckoning), so its own odometry chain goes on and reaches the others."""

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from contracts.se2 import se2_between, se2_compose
from node import crypto
from node.errors import DecodeError
from node.genesis import make_dev_genesis
from node.keys import Keys
from node.mapping.pgo import optimise
from node.messages import (
    KeyframeMsg,
    decode_keyframe_request,
    decode_message,
    encode_keyframe_request,
    encode_message,
)
from node.runtime import NodeConfig, NodeRuntime, Request
from simulator.keyframe_log import MAX_REPLY_KEYFRAMES, answer
from tests.faults.test_faults_inprocess import run
from tests.sealing import seal

KILLED = 3
FAULTS = [
    {"t": 60.0, "action": "kill", "robots": [KILLED]},
    {"t": 360.0, "action": "restart", "robots": [KILLED]},
]


@pytest.fixture(scope="module")
def restarted():
    return run(4, 600.0, FAULTS)


def test_every_node_holds_every_robots_whole_chain_again(restarted):
    own = {r: n.pose_graph.num_keyframes(r) for r, n in restarted.nodes.items()}
    truth = {r: len(k) for r, k in restarted.simulation.keyframe_ground_truth.items()}
    for robot, count in own.items():  # signed up to the last chunk period (5 s)
        assert truth[robot] - 3 <= count <= truth[robot]
    for node in restarted.nodes.values():
        assert {r: node.pose_graph.num_keyframes(r) for r in own} == own
        assert all(node.pose_graph.num_pending(r) == 0 for r in own)


def test_the_restarted_node_fetches_the_keyframes_it_missed_from_its_sensor_log(restarted):
    node = restarted.nodes[KILLED]
    assert node.counters["keyframe_requests"] >= 1
    assert node.counters["keyframes_recovered"] > 50  # five minutes of keyframes
    assert node.counters["odometry_keyframes_bridged"] == 0
    odometry = restarted.simulation.keyframe_odometry[KILLED]
    count = node.pose_graph.num_keyframes(KILLED)
    assert count == len(odometry)
    worst = max(
        max(map(abs, se2_between(odometry[kf], node.pose_graph.dead_reckoning_pose(KILLED, kf))))
        for kf in range(count)
    )
    assert worst < 1e-9  # the node's chain is its odometer's, keyframe for keyframe


def node_runtime(genesis, store=None):
    """Robot 0's runtime, with periodic optimisation out of the way."""
    config = NodeConfig(robot=0, pgo_interval_s=1e9)
    return NodeRuntime(config, genesis, crypto.dev_key(0), store, optimiser=optimise)


def keyframe(robot, k, pose, odometry):
    cov = (1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-5)
    return KeyframeMsg(robot, k, float(k), pose, odometry, cov)


def test_without_a_sensor_log_the_gap_is_bridged_from_the_dead_reckoning():
    genesis = make_dev_genesis(2, swarm="g")
    keys = Keys("g")
    node = node_runtime(genesis)
    step = (0.5, 0.0, 0.1)
    poses = [(0.0, 0.0, 0.0)]
    for _ in range(30):
        poses.append(se2_compose(poses[-1], step))
    seen = [*range(1, 6), *range(20, 31)]  # keyframes 6..19 published while the node was down
    for k in seen:
        sensor = keys.robot(0, "sensor")
        node.handle(sensor, seal(genesis, sensor, keyframe(0, k, poses[k], step)))
    (request,) = [a for a in node.drain() if isinstance(a, Request)]
    assert request.key == keys.robot(0, "keyframes") and json.loads(request.payload) == {"from": 6}
    assert node.pose_graph.num_keyframes(0) == 6 and node.pose_graph.num_pending(0) == 11
    node.handle_reply_done(request.tag)  # nobody answered
    assert node.counters["odometry_keyframes_bridged"] == 14
    assert node.pose_graph.num_keyframes(0) == 31 and node.pose_graph.num_pending(0) == 0
    for k in range(31):  # a constant-twist path: the bridge is exact here
        got = node.pose_graph.dead_reckoning_pose(0, k)
        assert max(map(abs, se2_between(poses[k], got))) < 1e-9


def test_a_capped_log_reply_is_followed_by_a_request_for_the_rest():
    genesis = make_dev_genesis(2, swarm="g")
    keys = Keys("g")
    node = node_runtime(genesis)
    step = (0.5, 0.0, 0.0)
    pose = lambda k: (0.5 * k, 0.0, 0.0)  # noqa: E731
    sensor, log = keys.robot(0, "sensor"), keys.robot(0, "keyframes")
    node.handle(sensor, seal(genesis, sensor, keyframe(0, 1, pose(1), step)))
    node.handle(sensor, seal(genesis, sensor, keyframe(0, 9, pose(9), step)))
    (first,) = [a for a in node.drain() if isinstance(a, Request)]
    for k in (2, 3, 4):  # the log gives part of the gap
        node.handle_reply(first.tag, seal(genesis, log, keyframe(0, k, pose(k), step)))
    node.handle_reply(first.tag, b"not a keyframe")
    # our own odometry from anyone but our sensor's log: refused, counted, nothing changed
    node.handle_reply(first.tag, encode_message(keyframe(0, 5, pose(5), step)))
    node.handle_reply(first.tag, seal(genesis, sensor, keyframe(0, 5, pose(5), step)))
    node.handle_reply_done(first.tag)
    (again,) = [a for a in node.drain() if isinstance(a, Request)]
    assert json.loads(again.payload) == {"from": 5}
    assert node.counters["dropped:auth:keyframes:unsigned"] == 2
    assert node.counters["dropped:auth:keyframes:bad_signature"] == 1  # sealed for another key
    for k in range(5, 9):
        node.handle_reply(again.tag, seal(genesis, log, keyframe(0, k, pose(k), step)))
    node.handle_reply_done(again.tag)
    assert node.pose_graph.num_keyframes(0) == 10 and node.counters["keyframes_recovered"] == 7
    assert not [a for a in node.drain() if isinstance(a, Request)]


def test_the_keyframe_log_answers_in_order_up_to_now_and_refuses_bad_requests():
    log = [keyframe(0, k, (0.1 * k, 0.0, 0.0), (0.1, 0.0, 0.0)) for k in range(2000)]
    replies = answer(log, 5, now=1e9)
    assert len(replies) == MAX_REPLY_KEYFRAMES
    assert [decode_message(r).keyframe for r in replies[:3]] == [5, 6, 7]
    assert [decode_message(r).keyframe for r in answer(log, 5, now=7.5)] == [5, 6, 7]
    assert decode_keyframe_request(encode_keyframe_request(17)) == 17


@given(st.binary(max_size=80) | st.from_regex(rb'\{"from": ?-?[0-9]{1,30}\}', fullmatch=True))
def test_keyframe_requests_decode_or_fail_with_one_line(payload):
    try:
        first = decode_keyframe_request(payload)
    except DecodeError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("keyframe request")
    else:
        assert 0 <= first < 2**32


def test_a_restarted_nodes_first_status_carries_its_heads_time_not_zero(tmp_path):
    """Before its first clock tick a restarted node knows the time of its head; a status at
    t = 0 made the faults timeline see its validated loop closures vanish and come back."""
    from node.runtime import Publish
    from node.store import BlockStore
    from tests.node.node_scenarios import genesis4, produce

    g = genesis4()
    with BlockStore(tmp_path / "ledger.sqlite", g) as store:
        ledger = store.load_ledger()
        for _ in range(3):
            block = produce(ledger)
            store.put_block(block)
        head_t = ledger.head.timestamp_ms / 1000.0
    with BlockStore(tmp_path / "ledger.sqlite", g) as store:
        node = node_runtime(g, store)
        node.announce()
        (status,) = [
            json.loads(a.payload)
            for a in node.drain()
            if isinstance(a, Publish) and a.key.endswith("/status")
        ]
    assert head_t > 0 and status["t"] == head_t and status["head"]["height"] == 3
