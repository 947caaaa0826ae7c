"""`bftslam swarm --robots N` for counts other than the scenario's 8: the arena is tiled (or
robots are placed at random) and the launcher says which; every node, the simulator and the
evaluation see N robots. Real processes over Zenoh on loopback, short runs.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from runfiles.recording import read_run

pytestmark = pytest.mark.integration


def run_swarm(out: Path, robots: int, *flags: str) -> tuple[dict, str]:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bftslam",
            "swarm",
            "--robots",
            str(robots),
            "--byzantine",
            "1",
            "--duration",
            "60",
            "--speed",
            "10",
            "--out",
            str(out),
            "--no-dashboard",
            "--json",
            *flags,
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout), proc.stderr


def robots_in_ground_truth(out: Path) -> set[int]:
    robots: set[int] = set()
    for topic, _log_ns, record in read_run(out / "run.mcap"):
        if topic.endswith("/groundtruth") and record["type"] == "ground_truth":
            robots.add(int(record["robot"]))
    return robots


@pytest.mark.parametrize(
    ("robots", "flags", "layout"),
    [
        (4, ("--scenario", "demo"), "demo: 4 robots, the first 4 of its 8 starting poses"),
        (
            16,
            ("--scenario", "demo"),
            "demo: 16 robots in the arena tiled 2 x 1, its 8 starting poses in every tile",
        ),
        (4, ("--layout", "random", "--scenario", "thesis"), "thesis: 4 robots, seeded random"),
    ],
)
def test_swarm_runs_any_robot_count(tmp_path: Path, robots: int, flags: tuple, layout: str):
    summary, stderr = run_swarm(tmp_path, robots, *flags)
    assert f"layout {layout}" in " ".join(stderr.split())
    assert summary["robots"] == robots
    assert summary["byzantine"] == [robots - 1]
    assert robots_in_ground_truth(tmp_path) == set(range(robots))
    simulator_log = (tmp_path / "logs" / "simulator.log").read_text()
    assert f"simulate: layout {layout}" in " ".join(simulator_log.split())
    for robot in range(robots):
        assert (tmp_path / f"node{robot}" / "ledger.sqlite").exists()
