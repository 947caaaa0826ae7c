"""The runtime's periodic jobs: every job at the first tick, then each on its own interval; a
full status stands in for the ordinary one and restarts its interval."""

from node.runtime.config import NodeConfig
from node.runtime.schedule import DueJobs, Schedule


def ticks(schedule, times):
    return {t: schedule.due(t) for t in times}


def test_every_job_is_due_at_the_first_tick_then_on_its_interval():
    config = NodeConfig(
        robot=0,
        head_interval_s=1.0,
        status_interval_s=5.0,
        full_status_interval_s=12.0,
        pgo_interval_s=60.0,
        posegraph_interval_s=5.0,
    )
    due = ticks(Schedule(config), [float(t) for t in range(0, 25)])
    assert due[0.0] == DueJobs(True, True, True, True)
    assert [t for t, d in due.items() if d.announce_head] == [float(t) for t in range(25)]
    assert [t for t, d in due.items() if d.sign_chunks] == [0.0, 5.0, 10.0, 15.0, 20.0]
    assert [t for t, d in due.items() if d.optimise] == [0.0]
    statuses = {t: d.status for t, d in due.items() if d.status is not None}
    # full at 0, 12, 24; ordinary ones 5 s after the last status of either kind
    full, ordinary = True, False
    assert statuses == {
        0.0: full, 5.0: ordinary, 10.0: ordinary,
        12.0: full, 17.0: ordinary, 22.0: ordinary,
        24.0: full,
    }  # fmt: skip


def test_a_late_tick_runs_each_job_once_and_counts_intervals_from_it():
    schedule = Schedule(NodeConfig(robot=0, head_interval_s=1.0))
    schedule.due(0.0)
    assert schedule.due(10.5).announce_head
    assert not schedule.due(11.0).announce_head
    assert schedule.due(11.5).announce_head
