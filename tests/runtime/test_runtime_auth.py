"""The authenticated control plane (``node.sealed``): a node acts on a clock tick, a proximity
graph, a control command, a sensor message or a keyframe-log reply only when the simulator's key
of the genesis sealed it for that key of that swarm; everything else is dropped, counted by
reason, and changes nothing. Ranges are validated at the edge (far-future and overflowing
ticks, stale graphs), so even a sealed message cannot freeze a node."""

from __future__ import annotations

import pytest

from node import crypto
from node.errors import GenesisError, Unauthenticated
from node.genesis import Genesis, make_dev_genesis
from node.keys import Keys
from node.mapping.pgo import optimise
from node.messages import (
    ClockTick,
    ControlCommand,
    KeyframeMsg,
    LoopClosureMeasurement,
    Message,
    ProximityGraph,
    encode_message,
)
from node.runtime import NodeConfig, NodeRuntime, Publish
from node.sealed import SEAL_SIZE, Sealer, SealVerifier
from tests.sealing import dev_sealer

GENESIS = make_dev_genesis(3, swarm="auth", signer_limit=1)
KEYS = Keys("auth")
CLOCK, PROXIMITY, CONTROL = (KEYS.swarm_topic(t) for t in ("clock", "proximity", "control"))
SENSOR = KEYS.robot(0, "sensor")
COV = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 1e-4)
SIM = dev_sealer(GENESIS)
OUTSIDER = Sealer(crypto.sha256(b"outsider"), GENESIS.genesis_hash)
ROBOT_KEY = Sealer(crypto.dev_key(1), GENESIS.genesis_hash)  # a valid key, the wrong role
OTHER_SWARM = Sealer(crypto.dev_simulator_key(), make_dev_genesis(3, swarm="other").genesis_hash)


def node(robot: int = 0) -> NodeRuntime:
    config = NodeConfig(robot=robot, pgo_interval_s=1e9, pgo_on_finish=False)
    return NodeRuntime(config, GENESIS, crypto.dev_key(robot), optimiser=optimise)


def measurement(k: int) -> LoopClosureMeasurement:
    return LoopClosureMeasurement(
        1.0, f"s{k}", 0, k, 1, k, (1.0, 0.0, 0.0), COV, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), "d"
    )


def forgeries(key: str, msg: Message) -> dict[str, bytes]:
    """Every way an outsider (or a robot) can fail to be the simulator, for ``msg`` on ``key``."""
    body = encode_message(msg)
    genuine = SIM.seal(key, msg)
    return {
        "unsigned": body,
        "unknown_signer": OUTSIDER.seal(key, msg),
        "unknown_signer:robot": ROBOT_KEY.seal(key, msg),
        "bad_signature:other_swarm": OTHER_SWARM.seal(key, msg),
        "bad_signature:other_key": SIM.seal(KEYS.robot(2, "sensor"), msg),
        "bad_signature:tampered": genuine.replace(b'"v":1', b'"v":1 '),
        # the simulator named as signer, the signature the outsider's
        "bad_signature:resigned": genuine[:-130] + OUTSIDER.seal(key, msg)[-130:],
        "unsigned:truncated_seal": genuine[: len(body) + SEAL_SIZE // 2] + b"}",
    }


def expect_reason(name: str) -> str:
    return name.split(":")[0]


def test_a_seal_opens_only_for_its_key_swarm_and_signer() -> None:
    tick = ClockTick(3.0, 1.0)
    verifier = SealVerifier(GENESIS.genesis_hash, SIM.public_key)
    assert verifier.open(CLOCK, SIM.seal(CLOCK, tick)) == tick
    for name, payload in forgeries(CLOCK, tick).items():
        with pytest.raises(Unauthenticated) as info:
            verifier.open(CLOCK, payload)
        assert info.value.reason == expect_reason(name), name


@pytest.mark.parametrize(
    ("key", "msg"),
    [
        (CLOCK, ClockTick(1e7, 1.0)),
        (PROXIMITY, ProximityGraph(1.0, ((0, 1), (0, 2)), 60.0)),
        (CONTROL, ControlCommand("finish", 1.0, 1.0)),
        (SENSOR, measurement(1)),
        (SENSOR, KeyframeMsg(0, 2**32 - 2, 1.0, (0.5, 0.0, 0.0), (0.5, 0.0, 0.0), COV)),
    ],
)
def test_forged_simulator_messages_are_dropped_and_counted(key: str, msg: Message) -> None:
    """Before: an outsider's clock tick at 1e7 froze every node, ``finish`` stopped them, a
    3600-s delay held their traffic, a forged measurement was signed as the node's own."""
    runtime = node()
    runtime.handle(CLOCK, SIM.seal(CLOCK, ClockTick(1.0, 1.0)))
    topic = key.rsplit("/", 1)[1]
    before = (runtime.now, runtime.neighbours, runtime.ingress_delay_s, runtime.finished)
    cases = forgeries(key, msg)
    for payload in cases.values():
        runtime.handle(key, payload)
    assert (runtime.now, runtime.neighbours, runtime.ingress_delay_s, runtime.finished) == before
    assert not runtime.ledger.mempool_transactions()
    assert runtime.pose_graph.num_keyframes(0) == 1 and runtime.pose_graph.num_pending(0) == 0
    dropped = {k: v for k, v in runtime.counters.items() if k.startswith("dropped:auth:")}
    expected: dict[str, int] = {}
    for name in cases:
        reason = f"dropped:auth:{topic}:{expect_reason(name)}"
        expected[reason] = expected.get(reason, 0) + 1
    assert dropped == expected


def test_the_genuine_seal_is_acted_on() -> None:
    runtime = node()
    runtime.handle(CLOCK, SIM.seal(CLOCK, ClockTick(1.0, 1.0)))
    runtime.handle(PROXIMITY, SIM.seal(PROXIMITY, ProximityGraph(1.0, ((0, 1),))))
    runtime.handle(SENSOR, SIM.seal(SENSOR, measurement(1)))
    assert runtime.now == 1.0 and runtime.neighbours == {1}
    assert len(runtime.ledger.mempool_transactions()) == 1
    runtime.handle(SENSOR, SIM.seal(SENSOR, measurement(1)))  # a replay of the same measurement
    assert len(runtime.ledger.mempool_transactions()) == 1
    assert runtime.counters["dropped:sensor:duplicate"] == 1
    runtime.handle(CONTROL, SIM.seal(CONTROL, ControlCommand("finish", 1.0, 1.0)))
    assert runtime.finished


def test_a_far_future_tick_even_sealed_cannot_freeze_the_node() -> None:
    """Before: one tick at t = 1e7 moved every node there and the chain stopped; 1e17 raised
    ``struct.error`` in block production."""
    runtime = node()
    for t in (1.0, 2.0):
        runtime.handle(CLOCK, SIM.seal(CLOCK, ClockTick(t, 1.0)))
    runtime.handle(CLOCK, SIM.seal(CLOCK, ClockTick(1e7, 1.0)))
    assert runtime.now == 2.0 and runtime.counters["dropped:clock_jump"] == 1
    overflow = SIM.seal_body(CLOCK, b'{"type":"clock","v":1,"t":1e17,"speed":1.0}')
    runtime.handle(CLOCK, overflow)
    assert runtime.now == 2.0 and runtime.counters["dropped:decode:clock"] == 1
    height = runtime.ledger.head.height
    t = 2.0
    while t < 30.0:
        t += 0.5
        runtime.handle(CLOCK, SIM.seal(CLOCK, ClockTick(t, 1.0)))
    assert runtime.now == 30.0 and runtime.ledger.head.height > height  # the chain goes on
    assert runtime.counters["runtime_errors"] == 0


def test_a_stale_proximity_graph_does_not_replace_the_latest() -> None:
    runtime = node()
    runtime.handle(PROXIMITY, SIM.seal(PROXIMITY, ProximityGraph(5.0, ((0, 1),))))
    runtime.handle(PROXIMITY, SIM.seal(PROXIMITY, ProximityGraph(4.0, ((0, 2),), 30.0)))
    assert runtime.neighbours == {1} and runtime.ingress_delay_s == 0.0
    assert runtime.counters["dropped:proximity_stale"] == 1


def test_unsigned_blocks_of_a_robot_never_come_from_a_sealed_topic() -> None:
    """Peers' gossip is not sealed (it carries its own signatures): a peer's sealed-looking
    publication on its own key is not mistaken for the simulator's."""
    runtime = node()
    runtime.handle(KEYS.robot(1, "sensor"), SIM.seal(KEYS.robot(1, "sensor"), measurement(2)))
    assert not runtime.ledger.mempool_transactions()
    assert not [a for a in runtime.drain() if isinstance(a, Publish) and a.key.endswith("/tx")]


def test_the_genesis_commits_to_the_simulator_key() -> None:
    g = make_dev_genesis(3, swarm="auth")
    assert Genesis.from_dict(g.to_dict()) == g
    other = make_dev_genesis(3, swarm="auth", simulator_key=OUTSIDER.public_key)
    assert other.genesis_hash != g.genesis_hash
    bare = make_dev_genesis(3, swarm="auth", simulator_key=None)
    assert bare.encode()[1] == 1 and g.encode()[1] == 2
    with pytest.raises(GenesisError, match="simulator_key"):
        make_dev_genesis(3, simulator_key=crypto.public_key(crypto.dev_key(0)))
    with pytest.raises(GenesisError, match="simulator_key"):
        Genesis.from_dict({**g.to_dict(), "simulator_key": "zz"})
    with pytest.raises(Exception, match="simulator_key"):
        NodeRuntime(NodeConfig(robot=0), bare, crypto.dev_key(0), optimiser=optimise)


def test_a_node_cut_off_for_longer_than_one_step_catches_up_with_the_clock() -> None:
    """Before: a node that missed the simulator's ticks for more than ``max_clock_step_s`` (a
    disconnected container) dropped every later tick as a jump and froze for good, which stalled
    the compose swarm's partition stage. Two consecutive sealed ticks confirm a jump."""
    runtime = node()
    runtime.handle(CLOCK, SIM.seal(CLOCK, ClockTick(1.0, 1.0)))
    step = runtime.config.max_clock_step_s
    runtime.handle(CLOCK, SIM.seal(CLOCK, ClockTick(1.0 + 2 * step, 1.0)))
    assert runtime.now == 1.0 and runtime.counters["dropped:clock_jump"] == 1
    runtime.handle(CLOCK, SIM.seal(CLOCK, ClockTick(1.1 + 2 * step, 1.0)))
    assert runtime.now == 1.1 + 2 * step
    assert runtime.counters["dropped:clock_jump"] == 1
