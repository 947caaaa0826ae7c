"""The pytest plugin of bftslam (entry point ``pytest11``: loaded by pytest once bftslam is
installed): fixtures that start a Byzantine swarm for your own integration tests.

- ``bftslam_in_process(**swarm) -> SwarmRun``: ``Swarm(**swarm).in_process()``, the whole swarm
  in the test's process on an in-memory bus (seconds, deterministic for a seed).
- ``bftslam_over_zenoh(speed=20.0, **swarm) -> SwarmRun``: ``Swarm(**swarm).over_zenoh(out)``,
  one process per node over Zenoh on loopback, its files in a folder of the test's
  ``tmp_path``.

Both are factories taking ``bftslam.api.Swarm``'s fields::

    def test_a_byzantine_robot_gains_no_reputation(bftslam_in_process):
        run = bftslam_in_process(robots=4, byzantine=1, attack="constant:9")
        assert run.reputations()[3] == 0

This module imports nothing of bftslam until a fixture is used, so that pytest sessions that use
none pay nothing for it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from bftslam.api import SwarmRun


@pytest.fixture
def bftslam_in_process() -> Callable[..., SwarmRun]:
    """A factory: ``bftslam_in_process(**swarm)`` runs ``Swarm(**swarm)`` in process."""
    from bftslam.api import Swarm

    def start(**swarm: Any) -> SwarmRun:
        return Swarm(**swarm).in_process()

    return start


@pytest.fixture
def bftslam_over_zenoh(tmp_path: Path) -> Callable[..., SwarmRun]:
    """A factory: ``bftslam_over_zenoh(speed=20.0, **swarm)`` runs ``Swarm(**swarm)`` as one
    process per node over Zenoh on loopback, in ``tmp_path/swarm<i>``."""
    from bftslam.api import Swarm

    count = 0

    def start(speed: float = 20.0, **swarm: Any) -> SwarmRun:
        nonlocal count
        count += 1
        return Swarm(**swarm).over_zenoh(tmp_path / f"swarm{count}", speed=speed)

    return start
