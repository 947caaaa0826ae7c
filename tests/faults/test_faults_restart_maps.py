"""A node down for 300 simulated seconds gets its map back: neighbours relay every robot's old
pose-graph chunks to it (not only the newest), and it bridges the keyframes its sensor published
while it was down, so its own odometry chain goes on and reaches the others."""

import pytest

from contracts.se2 import se2_between
from tests.faults.test_faults_inprocess import run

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


def test_the_restarted_node_bridges_its_gap_with_its_dead_reckoning(restarted):
    node = restarted.nodes[KILLED]
    bridged = node.counters["odometry_keyframes_bridged"]
    assert bridged > 50  # five minutes of keyframes
    odometry = restarted.simulation.keyframe_odometry[KILLED]
    count = node.pose_graph.num_keyframes(KILLED)
    off = [
        kf
        for kf in range(count)
        if max(map(abs, se2_between(odometry[kf], node.pose_graph.dead_reckoning_pose(KILLED, kf))))
        > 1e-6
    ]
    # Only interpolated keyframes differ from the odometer, and after the gap the chain is the
    # odometer's again: the bridge carries exactly the motion made while the node was down.
    assert off and max(off) - min(off) < bridged
    assert count - 1 not in off
