"""Neighbour-only delivery over real Zenoh: `bftslam swarm` as processes on loopback (explicit
endpoints, no multicast scouting), robots that drive in and out of each other's radio range.

Each node declares a subscriber per neighbour's gossip key and undeclares it when the
neighbour leaves (``node.transport.neighbours``), so the router never sends it an out-of-range
robot's gossip; before, every node received every robot's and dropped most of it (10,131
out-of-range deliveries in this very run)."""

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    out = tmp_path_factory.mktemp("neighbours") / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bftslam",
            "swarm",
            "--robots",
            "6",
            "--byzantine",
            "1",
            "--duration",
            "300",
            "--speed",
            "20",
            "--seed",
            "2",
            "--scenario",
            "demo",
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
    return json.loads(proc.stdout)


def test_no_gossip_arrives_from_out_of_range_as_robots_meet_and_part(summary):
    assert summary["dropped"]["neighbour_changes"] > 20  # the demo row breaks up
    at_arrival = summary["out_of_range_deliveries"] - summary["out_of_range_in_flight"]
    assert at_arrival == 0
    # Only what was in a node's inbox when its sender left range: a few, not thousands.
    assert summary["out_of_range_in_flight"] < 100


def test_the_swarm_still_validates_honest_loop_closures_only(summary):
    # (Robots that wander apart need not end on one chain; the partition test checks the heal.)
    assert summary["loop_closures"]["validated"] > 0
    assert summary["loop_closures"]["byzantine_validated"] == 0
    assert summary["chain"]["height"] > 10
