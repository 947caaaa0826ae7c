"""The node runtime on the in-memory bus: determinism, security, proximity filter, bad input."""

import dataclasses
import json

import pytest

from bftslam.inprocess import run_in_process
from bftslam.run_config import RunConfig
from contracts import Status
from node import crypto
from node.genesis import make_dev_genesis
from node.keys import Keys
from node.mapping.pgo import optimise
from node.messages import ClockTick, ProximityGraph
from node.runtime import NodeConfig, NodeRuntime, Publish
from simulator.scenario import default_scenario
from tests.sealing import dev_sealer, seal

# Everyone in radio range and a short run: loop closures form within minutes.
DENSE = default_scenario().with_overrides(comm_range=100.0, duration_s=600.0)


def fingerprint(result):
    return {
        robot: (n.ledger.head.hash, n.ledger.state.state_root(), json.dumps(n.latest_estimate_json))
        for robot, n in result.nodes.items()
    }


@pytest.fixture(scope="module")
def attacked_run():
    spec = RunConfig(DENSE, byzantine=(6, 7), attack="constant:9", mode="secured", seed=3)
    return run_in_process(spec)


def test_same_seed_is_bit_reproducible(attacked_run):
    spec = RunConfig(DENSE, byzantine=(6, 7), attack="constant:9", mode="secured", seed=3)
    assert fingerprint(run_in_process(spec)) == fingerprint(attacked_run)


def test_chains_converge_and_byzantine_closures_never_validate(attacked_run):
    nodes = attacked_run.nodes
    assert len({n.ledger.head.hash for n in nodes.values()}) == 1
    assert len({n.ledger.state.state_root() for n in nodes.values()}) == 1
    contract = nodes[0].ledger.state.contract
    byzantine = [r for r in contract.records if r.proposal.sender in (6, 7)]
    honest = [r for r in contract.records if r.proposal.sender not in (6, 7)]
    assert byzantine and honest
    assert all(r.status is not Status.VALIDATED for r in byzantine)
    assert any(r.status is Status.VALIDATED for r in honest)
    assert contract.reputation[6] == contract.reputation[7] == 0


def test_secured_mode_trusts_validated_weighs_pending_and_leaves_out_flagged(
    attacked_run, monkeypatch
):
    node = attacked_run.nodes[0]
    contract = node.ledger.state.contract
    validated = [r.proposal for r in contract.records if r.status is Status.VALIDATED]
    pending = [r.proposal for r in contract.records if r.status is Status.PENDING]
    refused = [r.proposal for r in contract.records if r.status is Status.REFUSED]
    assert validated and pending
    proposals, inliers = node.local_map.map_inputs("secured")
    assert proposals[: len(validated)] == validated
    assert inliers == set(range(len(validated)))
    mempool = {tx.proposal().edge_key for tx in node.ledger.mempool_transactions()}
    weighed = {p.edge_key for p in proposals[len(validated) :]}
    assert {p.edge_key for p in pending} <= weighed <= {p.edge_key for p in pending} | mempool
    assert not {p.edge_key for p in refused} & {p.edge_key for p in proposals}
    assert node.usable_loop_closures("contract-only") == validated
    estimate, _ = node.optimise_map("secured")
    assert estimate.robust == "gnc"
    assert all(estimate.inlier_weights[i] == 1.0 for i in inliers if i in estimate.inlier_weights)
    # The contract's negative evidence flags Byzantine robots (their proposals are refused);
    # once it flags a sender, none of its proposals enter the map, validated or pending.
    caught = contract.flagged_senders()
    assert caught and set(caught) <= {6, 7}
    assert not any(p.sender in caught for p in proposals)
    victim = proposals[len(validated)].sender
    monkeypatch.setattr(
        type(contract), "flagged_senders", lambda self: [*caught, victim], raising=False
    )
    flagged, _ = node.local_map.map_inputs("secured")
    assert flagged == [p for p in proposals if p.sender != victim] != proposals


def test_a_different_seed_gives_a_different_run(attacked_run):
    spec = RunConfig(DENSE, byzantine=(6, 7), attack="constant:9", mode="secured", seed=4)
    assert fingerprint(run_in_process(spec)) != fingerprint(attacked_run)


def make_node(robot=1, **config):
    genesis = make_dev_genesis(4, swarm="t")
    return NodeRuntime(
        NodeConfig(robot=robot, **config), genesis, crypto.dev_key(robot), optimiser=optimise
    )


def test_a_map_that_did_not_converge_is_refused_and_counted():
    genesis = make_dev_genesis(4, swarm="t")

    def stalled(graph, loop_closures, **kwargs):
        return dataclasses.replace(optimise(graph, loop_closures, **kwargs), converged=False)

    node = NodeRuntime(NodeConfig(robot=1), genesis, crypto.dev_key(1), optimiser=stalled)
    node.local_map.publish_estimate(final=True)
    assert node.counters["dropped:pgo:not_converged"] == 1
    assert node.latest_estimate_json is None and node.counters["pgo_runs"] == 0
    healthy = make_node()
    healthy.local_map.publish_estimate(final=True)
    assert healthy.latest_estimate_json is not None
    assert healthy.latest_estimate_json["converged"] is True


def test_proximity_filter_drops_peers_out_of_range():
    node = make_node()
    keys = Keys("t")
    other = make_node(robot=2)
    other.announce()
    head = next(a for a in other.drain() if isinstance(a, Publish) and a.key.endswith("/head"))
    node.handle(head.key, head.payload)
    assert node.counters["dropped:out_of_range"] == 1
    key = keys.swarm_topic("proximity")
    node.handle(key, seal(node.genesis, key, ProximityGraph(1.0, ((1, 2),))))
    node.handle(head.key, head.payload)
    assert node.counters["dropped:out_of_range"] == 1
    unfiltered = make_node(proximity_filter=False)
    unfiltered.handle(head.key, head.payload)
    assert unfiltered.counters["dropped:out_of_range"] == 0


@pytest.mark.parametrize(
    ("topic", "payload"),
    [
        ("tx", b"\x00garbage"),
        ("block", b""),
        ("head", b"\x41\x01" + b"\x00" * 10),
        ("posegraph", b"\xff" * 100),
        ("tx", b"\x54" * 70000),
    ],
)
def test_malformed_gossip_is_counted_and_changes_nothing(topic, payload):
    node = make_node(proximity_filter=False)
    before = (node.ledger.head, node.ledger.state.state_root())
    node.handle(Keys("t").robot(2, topic), payload)
    assert (node.ledger.head, node.ledger.state.state_root()) == before
    assert sum(v for k, v in node.counters.items() if k.startswith(f"dropped:decode:{topic}")) == 1


def test_bad_clock_and_control_are_dropped():
    node = make_node()
    keys = Keys("t")
    clock, control = keys.swarm_topic("clock"), keys.swarm_topic("control")
    node.handle(clock, seal(node.genesis, clock, ClockTick(10.0, 1.0)))
    node.handle(clock, seal(node.genesis, clock, ClockTick(5.0, 1.0)))
    node.handle(clock, b"{not json")
    node.handle(control, b'{"command": "explode"}')
    node.handle(control, dev_sealer(node.genesis).seal_body(control, b'{"command":"explode"}'))
    assert node.now == 10.0
    assert node.counters["dropped:clock_backwards"] == 1
    assert node.counters["dropped:auth:clock:unsigned"] == 1
    assert node.counters["dropped:auth:control:unsigned"] == 1
    assert node.counters["dropped:decode:control"] == 1
    assert not node.finished
