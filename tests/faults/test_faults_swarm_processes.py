"""Faults on real processes: `bftslam swarm --faults` SIGKILLs a node process, restarts it from
its data directory, delays every node-to-node message, partitions the swarm through the
simulator's proximity graph and heals it.
Real Zenoh on loopback (explicit endpoints, no multicast scouting, as the launcher does)."""

import json
import subprocess
import sys

import pytest

from node.genesis import load_genesis
from node.store import BlockStore

pytestmark = pytest.mark.integration

# Everyone in radio range; the thesis's first four starting poses.
SCENARIO = """
name = "dense-faults"
n_robots = 4
comm_range = 100.0
initial_poses = [[-7.0, 3.0, 0.0], [-2.0, 7.0, -1.5708], [6.0, 7.0, 3.1416], [10.5, 3.5, -1.5708]]
"""
FAULTS = """
[[fault]]
t = 40.0
action = "kill"
robots = [2]

[[fault]]
t = 80.0
action = "restart"
robots = [2]

[[fault]]
t = 95.0
action = "delay"
delay_s = 3.0

[[fault]]
t = 115.0
action = "heal"

[[fault]]
t = 130.0
action = "partition"
groups = [[0, 1], [2, 3]]

[[fault]]
t = 160.0
action = "heal"
"""


@pytest.fixture(scope="module")
def faulted_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("faults")
    (tmp / "dense.toml").write_text(SCENARIO)
    (tmp / "faults.toml").write_text(FAULTS)
    out = tmp / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bftslam",
            "swarm",
            "--robots",
            "4",
            "--byzantine",
            "0",
            "--duration",
            "200",
            "--speed",
            "10",
            "--seed",
            "2",
            "--pgo-interval",
            "1000",
            "--scenario",
            str(tmp / "dense.toml"),
            "--faults",
            str(tmp / "faults.toml"),
            "--out",
            str(out),
            "--no-dashboard",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out, json.loads(proc.stdout)


def test_a_sigkilled_node_restarts_from_its_store_without_losing_a_block(faulted_run):
    out, summary = faulted_run
    faults = summary["faults"]
    kill, restart = faults["injected"][0], faults["injected"][1]
    assert kill["action"] == "kill" and kill["t"] >= 40.0
    assert restart["action"] == "restart" and restart["persisted_blocks_lost"] == {"2": 0}
    (entry,) = faults["restarts"]
    assert entry["persisted_blocks"] >= 4 and entry["persisted_blocks_lost"] == 0
    assert entry["caught_up_t"] is not None and entry["catch_up_s"] < 60.0
    starts = [
        line
        for line in (out / "logs" / "node2.log").read_text().splitlines()
        if line.startswith("node 2: ledger")
    ]
    assert len(starts) == 2 and "at height 0" not in starts[1]
    # The keyframes published while it was down come back from the simulator's log.
    assert summary["dropped"]["keyframes_recovered"] > 0
    assert "odometry_keyframes_bridged" not in summary["dropped"]


def test_node_processes_hold_peer_messages_while_the_delay_is_in_force(faulted_run):
    _, summary = faulted_run
    delay = next(e for e in summary["faults"]["injected"] if e["action"] == "delay")
    assert delay["t"] == 95.0 and delay["delay_s"] == 3.0
    assert summary["dropped"]["ingress_delayed"] > 0
    assert "dropped:ingress_delay_overflow" not in summary["dropped"]


def test_the_swarm_reconverges_after_the_delay_and_the_partition_heal(faulted_run):
    out, summary = faulted_run
    faults = summary["faults"]
    assert len(faults["heals"]) == 2
    assert all(heal["converged_t"] is not None for heal in faults["heals"])
    assert faults["converged"] and faults["state_roots_agree"]
    assert summary["chain"]["heads_agree"] and summary["chain"]["state_roots_agree"]
    assert faults["loop_closures"]["dropped_without_reorg"] == 0
    genesis = load_genesis(out / "genesis.json")
    heads = set()
    for robot in range(4):
        with BlockStore(out / f"node{robot}" / "ledger.sqlite", genesis) as store:
            verdict = store.verify()
        assert verdict.fault is None
        heads.add((verdict.ledger.head.hash, verdict.ledger.state.state_root()))
    assert len(heads) == 1


def test_nodes_hear_only_their_neighbours_across_the_partition(faulted_run):
    _, summary = faulted_run
    # Each node subscribes to its neighbours' gossip as its first graph, the partition and the
    # heal change them (the restarted node counts from its restart): the router sends it
    # nothing else, so no gossip arrives from out of range. What a neighbour had sent before
    # it left and the node handles after the graph is refused by the node's own check and
    # counted as in flight.
    assert summary["dropped"]["neighbour_changes"] >= 8
    at_arrival = summary["out_of_range_deliveries"] - summary["out_of_range_in_flight"]
    assert at_arrival == 0


def test_a_node_restarted_just_before_the_end_still_finishes(tmp_path):
    # The restarted process subscribes seconds after the run ends: the launcher must say
    # `finish` again (before, it waited out the whole finish timeout, 600 s, then failed).
    from bftslam.swarm import SwarmOptions, run_swarm

    (tmp_path / "late.toml").write_text(
        '[[fault]]\nt = 10.0\naction = "kill"\nrobots = [1]\n\n'
        '[[fault]]\nt = 58.0\naction = "restart"\nrobots = [1]\n'
    )
    opts = SwarmOptions(
        robots=3,
        byzantine=0,
        duration=60.0,
        speed=20.0,
        out=tmp_path / "run",
        faults=str(tmp_path / "late.toml"),
        dashboard_port=None,
        finish_timeout_s=45.0,
    )
    summary = run_swarm(opts)  # SwarmError "timed out ... final map" without the resend
    [restart] = summary["faults"]["restarts"]
    assert restart["robot"] == 1 and restart["persisted_blocks_lost"] == 0
