"""Faults on the in-memory swarm: partitions hold and heal, killed nodes restart from their
stores, drop and delay still converge, and the ``faults`` report says what happened."""

import json

import pytest

from bftslam.experiment.single import run_one
from bftslam.experiment.suite import RunSpec
from bftslam.inprocess import run_in_process
from bftslam.run_config import RunConfig
from node.genesis import make_dev_genesis
from node.store import BlockStore
from simulator.faults import faults_from_list
from simulator.scenario import default_scenario

BASE = default_scenario()
NO_PGO = {"pgo_interval_s": float("inf"), "pgo_on_finish": False}
GROUP_A, GROUP_B = (0, 1, 2, 3), (4, 5, 6, 7)


def dense(n):
    """Everyone in radio range: the figures measure the protocol, not how robots meet."""
    return BASE.with_overrides(comm_range=100.0, n_robots=n, initial_poses=BASE.initial_poses[:n])


def run(n, duration, faults, tap=None, data_dir=None, **changes):
    spec = RunConfig(
        dense(n),
        seed=2,
        duration_s=duration,
        faults=faults_from_list(faults),
        node_overrides=NO_PGO,
        **changes,
    )
    return run_in_process(spec, tap=tap, data_dir=data_dir)


def heads_agree(result):
    nodes = [n for r, n in result.nodes.items() if r not in result.down]
    return (
        len({n.ledger.head.hash for n in nodes}) == 1
        and len({n.ledger.state.state_root() for n in nodes}) == 1
    )


PARTITION = [
    {"t": 40.0, "action": "partition", "groups": [list(GROUP_A), list(GROUP_B)]},
    {"t": 120.0, "action": "heal"},
]


@pytest.mark.parametrize("proximity_filter", [True, False])
def test_a_partition_stops_every_crossing_then_heals_to_one_head(proximity_filter):
    heads: dict[float, dict[int, str]] = {}

    def tap(key, payload, t):
        if key.endswith("/status"):
            status = json.loads(payload)
            heads.setdefault(status["t"], {})[status["robot"]] = status["head"]["hash"]

    result = run(8, 160.0, PARTITION, tap=tap, proximity_filter=proximity_filter)
    diverged = False
    for t in sorted(heads):
        if not 40.0 < t < 120.0:
            continue
        a = {heads[t][r] for r in GROUP_A}
        b = {heads[t][r] for r in GROUP_B}
        if diverged:  # no block, transaction or sync reply crosses once the sides split
            assert not a & b, t
        diverged |= not a & b
    assert diverged
    report = result.faults
    assert heads_agree(result) and report["converged"] and report["state_roots_agree"]
    heal = report["heals"][0]
    assert heal["t"] == 120.0 and heal["after_s"] is not None and heal["after_s"] <= 5.0
    assert report["reconverge_s"] == heal["after_s"]
    assert report["loop_closures"]["dropped_without_reorg"] == 0
    assert result.faults_wall["heals"][0] is not None


def test_a_killed_node_restarts_from_its_store_and_catches_up(tmp_path):
    faults = [
        {"t": 60.0, "action": "kill", "robots": [2]},
        {"t": 160.0, "action": "restart", "robots": [2]},
    ]
    result = run(4, 260.0, faults, data_dir=tmp_path)
    report = result.faults
    (restart,) = report["restarts"]
    assert restart["robot"] == 2 and restart["missed_s"] == pytest.approx(100.0)
    assert restart["persisted_blocks"] > 5 and restart["persisted_blocks_lost"] == 0
    assert restart["height_at_restart"] >= restart["persisted_blocks"] - 1
    assert restart["behind_blocks"] > 10
    assert restart["caught_up_t"] is not None and restart["catch_up_s"] <= 5.0
    assert heads_agree(result) and report["converged"] and not result.down
    genesis = make_dev_genesis(4, swarm="sim")
    with BlockStore(tmp_path / "node2" / "ledger.sqlite", genesis) as store:
        verdict = store.verify()
    assert verdict.fault is None
    assert verdict.ledger.head.hash == result.nodes[0].ledger.head.hash
    assert verdict.blocks >= restart["persisted_blocks"]


def test_a_node_still_down_at_the_end_is_left_out_of_convergence():
    result = run(4, 120.0, [{"t": 30.0, "action": "kill", "robots": [1]}])
    assert result.down == {1}
    assert result.faults["down"] == [1] and result.faults["converged"]
    assert result.nodes[0].ledger.head.height > result.nodes[1].ledger.head.height


@pytest.mark.parametrize(
    "fault",
    [
        {"t": 20.0, "action": "drop", "share": 0.3},
        {"t": 20.0, "action": "delay", "delay_s": 2.0},
    ],
    ids=["drop", "delay"],
)
def test_drop_and_delay_still_converge(fault):
    result = run(4, 240.0, [fault, {"t": 200.0, "action": "heal"}])
    report = result.faults
    assert heads_agree(result) and report["converged"]
    assert report["heals"][0]["converged_t"] is not None
    assert report["bus"]["held_at_end"] == 0
    if fault["action"] == "drop":
        assert report["bus"]["faulted_deliveries"] > 100
    assert report["loop_closures"]["dropped_without_reorg"] == 0


def test_a_faulted_run_reproduces_its_report_bit_for_bit():
    faults = [{"t": 20.0, "action": "drop", "share": 0.3}, {"t": 90.0, "action": "heal"}]
    first, second = run(4, 120.0, faults), run(4, 120.0, faults)
    assert json.dumps(first.faults, sort_keys=True) == json.dumps(second.faults, sort_keys=True)


def test_an_experiment_run_reports_its_faults():
    spec = RunSpec(
        suite="test",
        study="restart",
        scenario=dense(8),
        robots=8,
        byzantine=0,
        attack="none",
        seed=1,
        modes=("secured",),
        duration_s=150.0,
        faults=faults_from_list(
            [
                {"t": 40.0, "action": "kill", "robots": [5]},
                {"t": 100.0, "action": "restart", "robots": [5]},
            ]
        ),
    )
    outcome = run_one(spec)
    faults = outcome.summaries["secured"].faults
    assert faults is not None
    assert faults["restarts"][0]["persisted_blocks_lost"] == 0
    assert faults["converged"] and faults["schedule"][0]["action"] == "kill"
    assert outcome.spec.describe()["faults"][1]["action"] == "restart"


def test_a_restarted_node_keeps_its_own_odometry(tmp_path):
    # Our own keyframes exist nowhere else: the store keeps them across kill -9, so after a
    # quick restart the node's chain of keyframes is whole and it goes on sharing it.
    faults = [
        {"t": 60.0, "action": "kill", "robots": [2]},
        {"t": 60.1, "action": "restart", "robots": [2]},
    ]
    result = run(4, 150.0, faults, data_dir=tmp_path)
    taken = len(result.simulation.keyframe_ground_truth[2])
    assert result.nodes[2].pose_graph.num_keyframes(2) == taken
    # Shared chunks lag by at most one posegraph interval (5 s, ~2 keyframes).
    assert result.nodes[0].pose_graph.num_keyframes(2) >= taken - 3
