"""The public API as a user's integration test uses it: only ``bftslam.api`` and the fixtures of
the ``pytest11`` plugin (``bftslam.pytest_plugin``), nothing else of the project."""

from __future__ import annotations

import pytest

from bftslam.api import Head, Swarm, SwarmOptionsError

BYZANTINE = 3
"""The last of four robots; it sends every loop closure 9 m off (``constant:9``)."""


@pytest.fixture(scope="module")
def secured():
    """Four robots in the demo scenario for two simulated minutes, robot 3 Byzantine."""
    return Swarm(robots=4, byzantine=1, attack="constant:9", duration_s=120.0).in_process()


def test_the_contract_validates_no_byzantine_loop_closure(secured):
    assert secured.byzantine == (BYZANTINE,) and secured.honest == (0, 1, 2)
    reputation = secured.reputations()
    assert reputation[BYZANTINE] == 0
    assert all(reputation[r] > 0 for r in secured.honest)
    assert secured.summary.reputation == reputation
    closures = secured.summary.loop_closures
    assert closures.validated > 0 and closures.byzantine_validated == 0
    # Robot 0's map holds the honest robots' trajectories where they truly are.
    assert {0, 1, 2} <= set(secured.map(0))
    honest_ape = secured.summary.ape_honest.rmse
    assert honest_ape is not None and honest_ape < 0.5


def test_heads_and_ledgers_agree(secured):
    heads = secured.heads()
    assert set(heads) == {0, 1, 2, 3}
    assert all(isinstance(h, Head) and h.height > 0 for h in heads.values())
    for robot, head in heads.items():
        ledger = secured.ledger(robot)
        assert (ledger.head.height, ledger.head.hash.hex()) == head
    # Robots 0 and 2 end the demo in range of each other: one chain.
    assert heads[0] == heads[2]


def test_a_seed_reproduces_the_run(bftslam_in_process, secured):
    again = bftslam_in_process(robots=4, byzantine=1, attack="constant:9", duration_s=120.0)
    assert again.heads() == secured.heads()
    assert again.summary.deterministic_json() == secured.summary.deterministic_json()


def test_faults_given_as_tables_kill_and_restart_a_node(bftslam_in_process):
    run = bftslam_in_process(
        robots=4,
        duration_s=120.0,
        faults=[
            {"t": 30.0, "action": "kill", "robots": [1]},
            {"t": 60.0, "action": "restart", "robots": [1]},
        ],
    )
    assert run.summary.faults is not None
    [restart] = run.summary.faults["restarts"]
    assert restart["robot"] == 1 and restart["restarted_t"] == 60.0
    assert restart["persisted_blocks"] > 0 and restart["persisted_blocks_lost"] == 0
    assert run.heads()[1].height > restart["height_at_restart"]


@pytest.mark.parametrize(
    ("swarm", "message"),
    [
        ({"robots": 2}, "--robots"),
        ({"byzantine": 1, "attack": "teleport"}, "unknown attack"),
        ({"faults": [{"t": 5.0, "action": "kill", "robots": [9]}]}, "robot 9"),
        ({"scenario": "no-such-scenario"}, "no-such-scenario"),
    ],
)
def test_a_run_no_swarm_can_do_is_one_error_before_it_starts(swarm, message):
    with pytest.raises(SwarmOptionsError, match=message):
        Swarm(**swarm).in_process()


@pytest.mark.integration
def test_a_process_swarm_over_zenoh(bftslam_over_zenoh):
    run = bftslam_over_zenoh(robots=3, duration_s=60.0, speed=20.0)
    heads = run.heads()
    assert len(set(heads.values())) == 1 and heads[0].height > 0
    assert run.reputations() == run.reputations(robot=2)
    assert set(run.map(0)) == {0, 1, 2}
    assert run.summary.robots == 3 and run.summary.ape.count > 0
    assert run.estimate(0) is not None and run.estimate(0).final
