"""Neighbour-only delivery on the in-memory bus: per-peer subscribers, undeclared as peers leave,
never deliver an out-of-range peer's gossip; the runtime asks for them with ``Listen``."""

from __future__ import annotations

from bftslam.inprocess import attach, run_in_process
from bftslam.run_config import RunConfig
from node import crypto
from node.genesis import make_dev_genesis
from node.keys import Keys
from node.mapping.pgo import optimise
from node.messages import ClockTick, ProximityGraph, encode_message
from node.runtime import Listen, NodeConfig, NodeRuntime, Publish
from node.transport.memory import MemoryBus
from node.transport.neighbours import NeighbourSubscriptions
from simulator.scenario import load_scenario
from tests.sealing import seal

KEYS = Keys("t")


def gossip_keys(peer: int) -> list[str]:
    return [KEYS.robot(peer, "tx"), KEYS.robot(peer, "head")]


def test_only_the_current_neighbours_gossip_is_delivered() -> None:
    bus = MemoryBus()
    got: list[str] = []
    subs = NeighbourSubscriptions(bus.endpoint(0), gossip_keys, lambda k, p: got.append(k))
    senders = {r: bus.endpoint(r) for r in (1, 2, 3)}

    def everyone_speaks() -> None:
        for robot, ep in senders.items():
            ep.publish(KEYS.robot(robot, "tx"), b"x")
            ep.publish(KEYS.robot(robot, "block"), b"x")  # not a key asked for
        bus.deliver()

    everyone_speaks()
    assert got == []
    subs.update(frozenset({1, 3}))
    everyone_speaks()
    assert got == [KEYS.robot(1, "tx"), KEYS.robot(3, "tx")]
    got.clear()
    subs.update(frozenset({2}))
    everyone_speaks()
    assert got == [KEYS.robot(2, "tx")]
    assert (subs.declared, subs.undeclared, subs.changes) == (6, 4, 2)
    subs.close()
    got.clear()
    everyone_speaks()
    assert got == [] and bus.subscriber_count() == 0


def test_a_delivery_queued_before_the_peer_left_is_not_run() -> None:
    bus = MemoryBus()
    got: list[str] = []
    subs = NeighbourSubscriptions(bus.endpoint(0), gossip_keys, lambda k, p: got.append(k))
    subs.update(frozenset({1}))
    bus.endpoint(1).publish(KEYS.robot(1, "head"), b"h")
    subs.update(frozenset())  # the peer left while its head was queued
    bus.deliver()
    assert got == [] and bus.unsubscribed == 1


def test_delivery_order_follows_endpoints_not_subscription_time() -> None:
    bus = MemoryBus()
    order: list[int] = []
    late, early = bus.endpoint(), bus.endpoint()
    wildcard = bus.endpoint()
    early_sub = early.subscribe(KEYS.robot(5, "tx"), lambda k, p: order.append(2))
    late.subscribe(KEYS.robot(5, "tx"), lambda k, p: order.append(1))
    wildcard.subscribe(KEYS.all_robots("tx"), lambda k, p: order.append(3))
    bus.endpoint().publish(KEYS.robot(5, "tx"), b"x")
    bus.deliver()
    assert order == [1, 2, 3]
    early_sub.undeclare()
    early_sub.undeclare()  # idempotent
    bus.endpoint().publish(KEYS.robot(5, "tx"), b"x")
    bus.deliver()
    assert order == [1, 2, 3, 1, 3]


def make_node(robot: int, **config: object) -> NodeRuntime:
    genesis = make_dev_genesis(4, swarm="t")
    return NodeRuntime(
        NodeConfig(robot=robot, **config),  # type: ignore[arg-type]
        genesis,
        crypto.dev_key(robot),
        optimiser=optimise,
    )


GENESIS = make_dev_genesis(4, swarm="t")


def proximity(*edges: tuple[int, int]) -> bytes:
    return seal(GENESIS, KEYS.swarm_topic("proximity"), ProximityGraph(1.0, tuple(edges)))


def test_the_runtime_asks_for_its_neighbours_gossip_and_meets_them_a_tick_later() -> None:
    node = make_node(1)
    assert not any("*" in expr for expr in node.subscriptions())
    node.handle(KEYS.swarm_topic("proximity"), proximity((0, 1), (1, 2), (2, 3)))
    assert node.drain() == [Listen(frozenset({0, 2}))]
    node.handle(
        KEYS.swarm_topic("clock"), seal(GENESIS, KEYS.swarm_topic("clock"), ClockTick(1.0, 1.0))
    )
    heads = [a for a in node.drain() if isinstance(a, Publish) and a.key.endswith("/head")]
    assert len(heads) >= 2  # the rendezvous with 0 and 2 (and the periodic announcement)
    node.handle(KEYS.swarm_topic("proximity"), proximity((0, 1), (1, 2), (2, 3)))
    assert node.drain() == []  # no change, nothing asked
    node.handle(KEYS.swarm_topic("proximity"), proximity((2, 3)))
    assert node.drain() == [Listen(frozenset())]
    assert node.counters["neighbour_changes"] == 2
    gossip = [KEYS.robot(3, t) for t in ("tx", "block", "head", "posegraph")]
    assert node.peer_subscriptions(3) == gossip


def test_without_the_filter_a_node_hears_everyone_and_asks_for_nobody() -> None:
    node = make_node(1, proximity_filter=False)
    assert KEYS.all_robots("tx") in node.subscriptions()
    node.handle(KEYS.swarm_topic("proximity"), proximity((0, 1)))
    assert not [a for a in node.drain() if isinstance(a, Listen)]


def test_attached_runtimes_on_the_bus_follow_the_proximity_graph() -> None:
    bus = MemoryBus()
    nodes = {r: make_node(r) for r in range(3)}
    for robot, node in nodes.items():
        attach(node, bus.endpoint(robot))
    before = bus.subscriber_count()
    publisher = bus.endpoint()
    publisher.publish(KEYS.swarm_topic("proximity"), proximity((0, 1)))
    bus.deliver()
    assert bus.subscriber_count() == before + 2 * 4  # robots 0 and 1 hear each other
    for node in nodes.values():
        node.announce()
    publisher.publish(KEYS.swarm_topic("proximity"), proximity((0, 1)))
    bus.deliver()
    assert all(n.counters["dropped:out_of_range"] == 0 for n in nodes.values())


def test_an_in_process_run_delivers_nothing_out_of_range_and_still_validates() -> None:
    scenario = load_scenario("demo")  # robots meet at once, part in range, then move apart
    spec = RunConfig(scenario, byzantine=(6, 7), attack="constant:9", seed=1, duration_s=300.0)
    result = run_in_process(spec)
    assert sum(n.counters["dropped:out_of_range"] for n in result.nodes.values()) == 0
    assert sum(n.counters["neighbour_changes"] for n in result.nodes.values()) > 8
    validated = len(result.nodes[0].ledger.state.contract.validated_indices())
    assert validated > 0


class FakeTransport:
    """Records the node service's declarations (no Zenoh needed for the follower's logic)."""

    def __init__(self) -> None:
        self.subscribed: list[str] = []

    def subscribe(self, key_expr: str, on_sample: object) -> object:
        self.subscribed.append(key_expr)
        transport = self

        class Sub:
            def undeclare(self) -> None:
                transport.subscribed.remove(key_expr)

        return Sub()


def test_the_node_process_follows_only_graphs_the_simulator_sealed() -> None:
    import threading
    import time

    from bftslam.inprocess import dev_sealer
    from node.service import NodeService

    node = make_node(1)
    transport = FakeTransport()
    service = NodeService(node, transport)  # type: ignore[arg-type]
    key = KEYS.swarm_topic("proximity")
    stop = threading.Event()
    follower = threading.Thread(target=service._follow_graphs, args=(stop,), daemon=True)
    follower.start()
    try:
        outsider = encode_message(ProximityGraph(1.0, ((1, 2),)))  # unsealed
        service._on_proximity(key, outsider)
        time.sleep(0.5)
        assert service.neighbours.peers == frozenset() and transport.subscribed == []
        sealed = dev_sealer(node.genesis).seal(key, ProximityGraph(2.0, ((0, 1), (1, 2))))
        service._on_proximity(key, sealed)
        deadline = time.monotonic() + 5
        while service.neighbours.peers != {0, 2} and time.monotonic() < deadline:
            time.sleep(0.05)
        assert service.neighbours.peers == {0, 2}
        assert sorted(transport.subscribed) == sorted(
            node.peer_subscriptions(0) + node.peer_subscriptions(2)
        )
    finally:
        stop.set()
        follower.join(5)
