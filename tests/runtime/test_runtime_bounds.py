"""Pose-graph chunks and keyframe gaps a valid key may send: bounded (issue 12, item 3).

Old main: about 212 KB of RAM per 18.5 KB chunk with 2^24 slots per robot (any first keyframe,
overlapping chunks all kept), and a keyframe id near 2^32 bridged with one stored row per
missing keyframe.
"""

from pathlib import Path

import pytest

from node import crypto
from node.genesis import make_dev_genesis
from node.keys import Keys
from node.mapping.pgo import optimise
from node.messages import KeyframeMsg, ProximityGraph
from node.runtime import NodeConfig, NodeRuntime, own_odometry, pose_graph_relay
from node.store import BlockStore
from node.wire import MAX_CHUNK_KEYFRAMES, PoseGraphChunk
from tests.sealing import seal

KEYS = Keys("g")
GENESIS = make_dev_genesis(4, swarm="g")
COVARIANCE = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 1e-4)
STEP = ((0.5, 0.0, 0.0), COVARIANCE)
BYZ = 1


def node(store: BlockStore | None = None) -> NodeRuntime:
    config = NodeConfig(robot=0, pgo_interval_s=1e9, pgo_on_finish=False)
    runtime = NodeRuntime(config, GENESIS, crypto.dev_key(0), store, optimiser=optimise)
    key = KEYS.swarm_topic("proximity")
    runtime.handle(key, seal(GENESIS, key, ProximityGraph(0.0, ())))
    runtime.drain()
    return runtime


def chunk(first: int, count: int = MAX_CHUNK_KEYFRAMES, owner: int = BYZ) -> bytes:
    entries = (STEP,) * count
    signed = PoseGraphChunk(GENESIS.genesis_hash, owner, first, entries).signed(
        crypto.dev_key(owner)
    )
    return signed.encode()


def held(runtime: NodeRuntime, owner: int = BYZ) -> list[int]:
    return sorted(runtime.relay.chunks.get(owner, {}))


def test_overlapping_chunks_are_refused() -> None:
    runtime = node()
    runtime.relay.handle_chunk(chunk(1))
    for first in range(2, 40):
        runtime.relay.handle_chunk(chunk(first))
    assert held(runtime) == [1]
    assert runtime.counters["dropped:posegraph:overlap"] == 38
    runtime.relay.handle_chunk(chunk(1 + MAX_CHUNK_KEYFRAMES))  # the next one: contiguous
    assert held(runtime) == [1, 1 + MAX_CHUNK_KEYFRAMES]
    assert runtime.pose_graph.num_keyframes(BYZ) == 1 + 2 * MAX_CHUNK_KEYFRAMES


def test_a_chunk_far_beyond_the_robot_s_chain_is_refused() -> None:
    runtime = node()
    for first in (2**24, 2**32 - 300, 2 + pose_graph_relay.MAX_KEYFRAME_GAP):
        runtime.relay.handle_chunk(chunk(first))
    assert held(runtime) == []
    assert runtime.pose_graph.num_pending(BYZ) == 0
    assert runtime.counters["dropped:posegraph:too_far"] == 3
    runtime.relay.handle_chunk(chunk(1 + pose_graph_relay.MAX_KEYFRAME_GAP))  # a gap in bounds
    assert held(runtime) == [1 + pose_graph_relay.MAX_KEYFRAME_GAP]


def test_keyframes_held_per_robot_are_capped(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(pose_graph_relay, "MAX_KEYFRAMES_PER_ROBOT", 2 * MAX_CHUNK_KEYFRAMES)
    runtime = node()
    for i in range(4):
        runtime.relay.handle_chunk(chunk(1 + i * MAX_CHUNK_KEYFRAMES))
    assert len(held(runtime)) == 2
    assert runtime.counters["dropped:posegraph:robot_full"] == 2
    runtime.relay.handle_chunk(chunk(1, owner=2))  # another robot's chunks still get in
    assert held(runtime, owner=2) == [1]


def keyframe(k: int) -> bytes:
    msg = KeyframeMsg(0, k, float(k), (0.5 * k, 0.0, 0.0), STEP[0], COVARIANCE)
    return seal(GENESIS, KEYS.robot(0, "sensor"), msg)


def test_a_keyframe_far_beyond_our_chain_is_refused(tmp_path: Path) -> None:
    with BlockStore(tmp_path / "ledger.sqlite", GENESIS) as store:
        runtime = node(store)
        for k in (1, 2, 3):
            runtime.handle(KEYS.robot(0, "sensor"), keyframe(k))
        runtime.handle(KEYS.robot(0, "sensor"), keyframe(2**32 - 2))
        assert runtime.counters["dropped:sensor:keyframe_gap"] == 1
        assert runtime.pose_graph.num_pending(0) == 0
        assert not any(a for a in runtime.drain() if "keyframes" in getattr(a, "key", ""))
        runtime.odometry.bridge_gaps()
        assert len(store.load_odometry()) == 3  # old main: 199,999 rows from one message
        gap = own_odometry.MAX_KEYFRAME_GAP
        runtime.handle(KEYS.robot(0, "sensor"), keyframe(3 + gap))  # the largest gap allowed
        assert runtime.pose_graph.num_pending(0) == 1


def test_the_chunk_decode_memo_is_small() -> None:
    """Decoding precedes every check: a flood of distinct chunks, signed or not, must not be
    kept (old main memoised 4,096 decoded chunks, ~390 MB)."""
    from node import wire

    for first in range(1, 300):
        wire.PoseGraphChunk.decode(chunk(first * 7919))
    assert wire._decode_chunk_bytes.cache_info().currsize <= 128
