"""The ``delay`` fault in a process swarm: a node holds peer messages for the ``delay_s`` that
the simulator's proximity graph carries (``node.ingress``), in simulated time, in order."""

from node import crypto
from node.genesis import make_dev_genesis
from node.ingress import MAX_HELD, MAX_HELD_BYTES, HeldDeliveries
from node.keys import Keys
from node.mapping.pgo import optimise
from node.messages import ClockTick, ProximityGraph
from node.runtime import NodeConfig, NodeRuntime, Publish
from simulator.faults import FaultEvent, FaultSchedule
from simulator.scenario import default_scenario
from simulator.simulation import Simulation
from tests.sealing import seal

# Robot 0 may sign every block in turn or not, so it publishes one every few seconds.
GENESIS = make_dev_genesis(2, swarm="t", signer_limit=1)
KEYS = Keys("t")


def node(robot):
    config = NodeConfig(robot=robot, pgo_interval_s=1e9)
    return NodeRuntime(config, GENESIS, crypto.dev_key(robot), optimiser=optimise)


def clock(runtime, t):
    key = KEYS.swarm_topic("clock")
    runtime.handle(key, seal(GENESIS, key, ClockTick(t, 1.0)))


def proximity(runtime, t, delay_s):
    graph = ProximityGraph(t, ((0, 1),), delay_s)
    key = KEYS.swarm_topic("proximity")
    runtime.handle(key, seal(GENESIS, key, graph))


def blocks_published(runtime):
    return [a for a in runtime.drain() if isinstance(a, Publish) and a.key.endswith("/block")]


def run_pair(delay_s, until=30.0, step=0.5):
    """Robot 0 produces blocks; each is handed to robot 1 the moment it is published. Returns
    ``[(published at, imported by robot 1 at)]`` per block."""
    producer, receiver = node(0), node(1)
    for r in (producer, receiver):
        proximity(r, 0.0, delay_s)
    published: dict[bytes, float] = {}
    imported: dict[bytes, float] = {}
    t = 0.0
    while t < until:
        t = round(t + step, 6)
        clock(producer, t)
        clock(receiver, t)
        receiver.drain()
        for action in blocks_published(producer):
            receiver.handle(action.key, action.payload)
        for h in producer.ledger.canonical_hashes()[1:]:  # not the genesis block
            if producer.ledger.block(h).header.signer == 0:
                published.setdefault(h, t)
        for h in published:
            if receiver.ledger.block(h) is not None:
                imported.setdefault(h, t)
    return [(published[h], imported.get(h)) for h in published], receiver


def test_peer_blocks_are_handled_delay_s_later_in_simulated_time():
    prompt, _ = run_pair(0.0)
    delayed, receiver = run_pair(4.0)
    assert len(prompt) >= 3 and len(delayed) >= 3
    assert all(got == sent for sent, got in prompt)
    arrived = [(sent, got) for sent, got in delayed if got is not None]
    assert arrived and all(4.0 <= got - sent <= 4.5 for sent, got in arrived)
    assert receiver.counters["ingress_delayed"] >= len(arrived)


def test_lifting_the_delay_drains_what_is_held_in_order():
    held = HeldDeliveries()
    assert held.hold(0.0, ("a",)) and held.hold(1.0, ("b",)) and held.hold(2.0, ("c",))
    assert held.due(5.9, 5.0) == [("a",)]
    assert held.due(6.0, 0.0) == [("b",), ("c",)]  # delay lifted: all of it, in order
    assert not held and held.due(100.0, 5.0) == []


def test_the_next_graph_supersedes_a_long_delay():
    """A graph holding peer traffic for a minute does not hold it past the next graph's delay
    (before: what was held under 3600 s stayed held for an hour)."""
    receiver = node(1)
    proximity(receiver, 0.0, 60.0)
    receiver.handle(KEYS.robot(0, "head"), b"x")
    assert len(receiver.proximity.held) == 1
    proximity(receiver, 1.0, 0.5)
    clock(receiver, 1.0)
    assert len(receiver.proximity.held) == 0
    assert receiver.counters["dropped:decode:head"] == 1  # handled, not held any longer
    too_long = ProximityGraph(2.0, ((0, 1),), 60.0)
    key = KEYS.swarm_topic("proximity")
    payload = seal(GENESIS, key, too_long).replace(b'"delay_s":60.0', b'"delay_s":3600.0')
    receiver.handle(key, payload)  # the seal no longer matches: refused before any parsing
    assert receiver.ingress_delay_s == 0.5


def test_a_full_hold_drops_and_counts():
    held = HeldDeliveries()
    for k in range(MAX_HELD):
        assert held.hold(0.0, (k,))
    assert not held.hold(0.0, ("one too many",))
    big = HeldDeliveries()
    assert big.hold(0.0, ("sample", 0, "block", b"x" * (MAX_HELD_BYTES - 10)))
    assert not big.hold(0.0, ("sample", 0, "block", b"x" * 11))  # the byte bound
    receiver = node(1)
    proximity(receiver, 0.0, 1.0)
    receiver.proximity.held = held
    receiver.handle(KEYS.robot(0, "head"), b"x")
    assert receiver.counters["dropped:ingress_delay_overflow"] == 1


def test_the_process_simulator_puts_the_delay_in_force_on_its_proximity_graphs():
    scenario = default_scenario().with_overrides(duration_s=30.0)
    schedule = FaultSchedule(
        (FaultEvent(10.0, "delay", delay_s=2.5), FaultEvent(20.0, "heal")), "test"
    )
    graphs = [
        m
        for m in Simulation(scenario, seed=1, faults=schedule, link_faults=True).run()
        if isinstance(m, ProximityGraph)
    ]
    assert {g.delay_s for g in graphs if g.t < 10.0} == {0.0}
    assert {g.delay_s for g in graphs if 10.0 <= g.t < 20.0} == {2.5}
    assert {g.delay_s for g in graphs if g.t >= 20.0} == {0.0}
    assert any(g.t == 10.0 for g in graphs) and any(g.t == 20.0 for g in graphs)
    # The in-process simulator leaves the delay to the in-memory bus.
    inprocess = Simulation(scenario, seed=1, faults=schedule).run()
    assert {m.delay_s for m in inprocess if isinstance(m, ProximityGraph)} == {0.0}
