"""Scenario defaults and TOML loading errors."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from simulator.errors import ScenarioError
from simulator.scenario import (
    SCENARIOS_DIR,
    Scenario,
    default_scenario,
    load_scenario,
    scenario_from_dict,
)
from simulator.world import World, point_segment_distance


def test_thesis_file_equals_default() -> None:
    assert load_scenario(SCENARIOS_DIR / "thesis.toml") == default_scenario()
    assert load_scenario("thesis") == default_scenario()


def test_thesis_defaults() -> None:
    sc = default_scenario()
    x0, y0, x1, y1 = sc.arena
    assert (x1 - x0, y1 - y0) == (22.5, 19.5)
    assert sc.n_robots == 8 and sc.duration_s == 2400.0 and sc.forward_speed == 0.12
    assert {(s.x, s.y) for s in sc.scenes} == {
        (12, 1), (8, 9), (8, -7), (4, 1), (0, 9), (0, -7), (-4, 1), (-8, 9), (-8, -7)
    }  # fmt: skip
    half = sc.wall_thickness / 2
    for s in sc.scenes:
        assert x0 < s.x < x1 and y0 < s.y < y1
        for wall in sc.walls:
            assert point_segment_distance(s.x, s.y, wall) - half >= 1.9


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("n_robot = 8\n", "unknown key 'n_robot'"),
        ('n_robots = "8"\n', "key 'n_robots' must be an integer"),
        ("n_robots = 8.0\n", "key 'n_robots' must be an integer"),
        ("dt = true\n", "key 'dt' must be a number"),
        ("dt = nan\n", "key 'dt' must be finite"),
        ("dt = -0.1\n", "dt must be > 0"),
        ("arena = [0, 0, 1]\n", "key 'arena' must be a list of 4 numbers"),
        ("arena = [1, 0, 0, 1]\n", "arena must be"),
        ("walls = [[0, 0, 1]]\n", "key 'walls' must be a list of 4 numbers"),
        ("robots_are_obstacles = 1\n", "key 'robots_are_obstacles' must be true or false"),
        ('turn_direction = "up"\n', "turn_direction must be"),
        ("turn_time_min = 7.0\n", "turn_time_min must be <= turn_time_max"),
        ("initial_poses = [[0, 0, 0]]\n", "initial_poses must hold n_robots"),
        ("[[scenes]]\nname = 's'\nx = 1\n", "key 'scenes' entries must be tables"),
        ("odometry_alphas = [1, 2, 3]\n", "key 'odometry_alphas' must be a list of 4"),
        ("dt = = 1\n", "invalid TOML"),
    ],
)
def test_bad_files(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert fragment in message
    assert str(path) in message
    assert "\n" not in message


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")


def test_partial_file_keeps_defaults(tmp_path: Path) -> None:
    path = tmp_path / "small.toml"
    path.write_text("n_robots = 3\ninitial_poses = []\nduration_s = 60\nseed = 7\n")
    sc = load_scenario(path)
    assert sc.n_robots == 3 and sc.initial_poses == () and sc.seed == 7
    assert sc.duration_s == 60.0 and isinstance(sc.duration_s, float)
    assert sc.scenes == default_scenario().scenes


def test_overlapping_initial_poses_are_refused() -> None:
    import numpy as np

    sc = scenario_from_dict({"n_robots": 2, "initial_poses": [[0, -2, 0], [0.1, -2, 0]]})
    rngs = [np.random.default_rng(i) for i in range(2)]
    with pytest.raises(ScenarioError, match="overlaps initial_poses"):
        World(sc, rngs)
    inside_wall = Scenario(n_robots=1, initial_poses=((0.0, 1.0, 0.0),))
    with pytest.raises(ScenarioError, match="overlaps a wall"):
        World(inside_wall, rngs[:1])
    assert math.isclose(default_scenario().with_overrides(dt=0.05).dt, 0.05)
