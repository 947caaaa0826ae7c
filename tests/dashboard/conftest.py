"""One real in-process run shared by the dashboard tests (8 robots, 2 Byzantine, 600 s)."""

import pytest

from bftslam.inprocess import run_in_process
from bftslam.run_config import RunConfig
from simulator.scenario import default_scenario

# Everyone in radio range: loop closures are proposed within minutes and validated by 600 s.
DENSE = default_scenario().with_overrides(comm_range=100.0)
BYZANTINE = (6, 7)


@pytest.fixture(scope="session")
def dense_run():
    """``(InProcessResult, [(key, payload, sim t), ...])`` of every publication of the run."""
    messages = []
    spec = RunConfig(DENSE, byzantine=BYZANTINE, attack="constant:9", seed=3, duration_s=600.0)
    result = run_in_process(spec, tap=lambda key, payload, t: messages.append((key, payload, t)))
    return result, messages
