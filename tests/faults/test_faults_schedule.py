"""Fault schedules: TOML parsing, one-line errors, the folded state, suites and the simulator."""

import pytest

from bftslam.experiment.suite import SuiteError, load_suite
from simulator.faults import FaultError, FaultSchedule, faults_from_list, load_faults
from simulator.scenario import default_scenario, load_scenario
from simulator.simulation import Simulation

PARTITION = """
[[fault]]
t = 10.0
action = "partition"
groups = [[0, 1], [2, 3]]

[[fault]]
t = 5.0
action = "kill"
robots = [1]

[[fault]]
t = 20.0
action = "heal"

[[fault]]
t = 30.0
action = "restart"
robots = [1]
"""


def test_a_fault_file_loads_in_time_order_and_folds_into_states(tmp_path):
    path = tmp_path / "faults.toml"
    path.write_text(PARTITION)
    schedule = load_faults(path).check(4)
    assert [e.action for e in schedule.events] == ["kill", "partition", "heal", "restart"]
    assert schedule.killed() == {1}
    during = schedule.state_at(15.0)
    assert during.down == {1} and not during.linked(0, 2) and during.linked(2, 3)
    healed = schedule.state_at(25.0)
    assert healed.linked(0, 2) and healed.down == {1} and not healed.healthy
    assert schedule.state_at(30.0).healthy
    assert schedule.describe()[1] == {"t": 10.0, "action": "partition", "groups": [[0, 1], [2, 3]]}


def test_a_scenario_may_carry_its_fault_schedule(tmp_path):
    path = tmp_path / "scenario.toml"
    path.write_text('name = "with-faults"\ncomm_range = 7.0\n' + PARTITION)
    assert load_scenario(path).comm_range == 7.0
    assert len(load_faults(path)) == 4
    assert not load_faults("thesis")  # a scenario without [[fault]]: an empty schedule


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('[[fault]]\nt = 1.0\naction = "explode"\n', "fault 0: key 'action' must be one of"),
        ('[[fault]]\naction = "heal"\n', "fault 0: key 't'"),
        ('[[fault]]\nt = -1.0\naction = "heal"\n', "key 't' must be a finite number >= 0"),
        ('[[fault]]\nt = 1.0\naction = "kill"\n', "key 'robots' is required by kill"),
        ('[[fault]]\nt = 1.0\naction = "drop"\nshare = 1.5\n', "key 'share' must be a number"),
        ('[[fault]]\nt = 1.0\naction = "delay"\ndelay_s = "2"\n', "key 'delay_s' must be"),
        ('[[fault]]\nt = 1.0\naction = "heal"\nrobots = [1]\n', "unknown key 'robots' for heal"),
        ('[[fault]]\nt = 1.0\naction = "partition"\ngroups = [[0, 1]]\n', "two non-empty groups"),
        ('[[fault]]\nt = 1.0\naction = "restart"\nrobots = [2]\n', "is not down"),
        ('[[fault]]\nt = 1.0\naction = "kill"\nrobots = [9]\n', "robot 9 is not in a swarm of 4"),
        (
            '[[fault]]\nt = 1.0\naction = "partition"\ngroups = [[0, 1], [2]]\n',
            "every robot 0..3 (missing 3)",
        ),
        ("fault = 3\n", "key 'fault' must be an array of tables"),
        ("bogus = 3\n", "unknown key 'bogus'"),
        ("[[fault]\n", "invalid TOML"),
    ],
)
def test_a_broken_fault_file_gives_one_line_naming_the_file_and_key(tmp_path, body, message):
    path = tmp_path / "broken.toml"
    path.write_text(body)
    with pytest.raises(FaultError) as err:
        load_faults(path).check(4)
    text = str(err.value)
    assert str(path) in text and message in text and "\n" not in text


def test_the_simulator_cuts_links_across_a_partition_regardless_of_range():
    base = default_scenario()
    scenario = base.with_overrides(
        comm_range=100.0, n_robots=4, initial_poses=base.initial_poses[:4]
    )
    schedule = faults_from_list(
        [
            {"t": 1.0, "action": "partition", "groups": [[0, 1], [2, 3]]},
            {"t": 2.0, "action": "heal"},
        ]
    )
    sim = Simulation(scenario, seed=1, faults=schedule)
    graphs = {}
    while sim.t < 3.0:
        for msg in sim.step():
            if type(msg).__name__ == "ProximityGraph":
                graphs[msg.t] = set(msg.edges)
    everyone = {(i, j) for i in range(4) for j in range(i + 1, 4)}
    assert graphs[0.0] == everyone
    assert graphs[1.0] == {(0, 1), (2, 3)}
    assert graphs[2.0] == everyone


def test_link_loss_leaves_out_a_share_of_the_proximity_edges():
    scenario = default_scenario().with_overrides(comm_range=100.0)
    schedule = faults_from_list([{"t": 0.0, "action": "drop", "share": 0.5}])
    sim = Simulation(scenario, seed=1, faults=schedule, link_faults=True)
    kept = []
    while sim.t < 60.0:
        kept += [len(m.edges) for m in sim.step() if type(m).__name__ == "ProximityGraph"]
    share = 1 - sum(kept) / (28 * len(kept))
    assert 0.35 < share < 0.65


def test_a_suite_study_carries_faults_inline_or_from_a_file(tmp_path):
    (tmp_path / "faults.toml").write_text(
        '[[fault]]\nt = 50.0\naction = "kill"\nrobots = [3]\n'
        '[[fault]]\nt = 90.0\naction = "restart"\nrobots = [3]\n'
    )
    suite = tmp_path / "suite.toml"
    suite.write_text(
        '[[study]]\nname = "file"\nfaults = "faults.toml"\n'
        '[[study]]\nname = "inline"\nfaults = [{ t = 5.0, action = "drop", share = 0.1 }]\n'
    )
    runs = load_suite(suite).runs()
    assert [len(r.faults) for r in runs] == [2, 1]
    assert runs[0].describe()["faults"][0] == {"t": 50.0, "action": "kill", "robots": [3]}
    suite.write_text('[[study]]\nname = "bad"\nfaults = [{ t = 5.0, action = "kill" }]\n')
    with pytest.raises(SuiteError, match=r"study 'bad': key 'faults': .*'robots' is required"):
        load_suite(suite)


def test_the_shipped_faults_suite_loads():
    runs = load_suite("faults").runs()
    assert {r.study for r in runs} >= {"partition44", "restart300", "drop20", "delay2"}
    assert all(isinstance(r.faults, FaultSchedule) and r.faults for r in runs)
