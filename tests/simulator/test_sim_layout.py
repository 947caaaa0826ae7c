"""Any robot count in a shipped scenario: ``simulator.tiling.laid_out`` (``--robots N``) and
the demo scenario's start."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulator.errors import ScenarioError
from simulator.scenario import default_scenario, load_scenario
from simulator.tiling import laid_out, tiled_scenario
from simulator.world import World


def world_of(scenario, seed: int = 1) -> World:
    rngs = [np.random.default_rng([seed, i]) for i in range(scenario.n_robots)]
    return World(scenario, rngs, np.random.default_rng(seed))


@pytest.mark.parametrize("robots", [3, 4, 5, 7])
def test_fewer_robots_than_the_base_keep_its_arena_and_first_poses(robots: int) -> None:
    base = default_scenario()
    scenario, line = laid_out(base, robots)
    assert scenario.arena == base.arena and scenario.scenes == base.scenes
    assert scenario.initial_poses == base.initial_poses[:robots]
    assert f"first {robots} of its 8 starting poses" in line
    world_of(scenario)


@pytest.mark.parametrize("robots", [16, 32, 64])
def test_power_of_two_multiples_are_the_suites_tiling(robots: int) -> None:
    base = default_scenario()
    scenario, line = laid_out(base, robots)
    assert scenario == tiled_scenario(base, robots)
    assert "experiment suites' layout" in line and "tiled" in line
    world_of(scenario)


@pytest.mark.parametrize("robots", [9, 12, 24, 33, 63])
def test_other_counts_take_the_first_poses_of_the_smallest_tiling(robots: int) -> None:
    base = default_scenario()
    tiles = 1 << math.ceil(math.log2(robots / 8))
    scenario, line = laid_out(base, robots)
    grid = tiled_scenario(base, 8 * tiles)
    assert scenario.arena == grid.arena and scenario.walls == grid.walls
    assert scenario.initial_poses == grid.initial_poses[:robots]
    assert scenario.n_robots == robots and f"of its {8 * tiles} starting poses" in line
    world_of(scenario)


@pytest.mark.parametrize("robots", [4, 8, 12, 16])
def test_random_layout_places_every_robot_in_the_same_arena(robots: int) -> None:
    base = default_scenario()
    scenario, line = laid_out(base, robots, "random")
    assert scenario.initial_poses == () and "seeded random placement" in line
    assert scenario.arena == laid_out(base, robots)[0].arena
    world = world_of(scenario)
    assert len(world.initial_poses) == robots
    assert world.initial_poses != world_of(scenario, seed=2).initial_poses
    assert world.initial_poses == world_of(scenario).initial_poses


def test_a_base_without_poses_tiles_its_arena_for_random_placement() -> None:
    base = default_scenario().with_overrides(initial_poses=())
    scenario, line = laid_out(base, 16)
    assert scenario.initial_poses == () and "tiled 2 x 1" in line and "random" in line
    assert len(world_of(scenario).initial_poses) == 16


def test_the_base_count_is_the_scenario_itself() -> None:
    base = load_scenario("demo")
    assert laid_out(base, 8) == (base, "demo: 8 robots, its starting poses")


def test_bad_layouts_are_refused() -> None:
    with pytest.raises(ScenarioError, match="layout must be one of tiled, random"):
        laid_out(default_scenario(), 8, "grid")
    with pytest.raises(ScenarioError, match="n_robots must be >= 1"):
        laid_out(default_scenario(), 0)


def test_demo_is_the_thesis_but_for_where_the_robots_start() -> None:
    demo, thesis = load_scenario("demo"), default_scenario()
    assert demo.with_overrides(name="thesis", initial_poses=thesis.initial_poses) == thesis
    scene = next(s for s in demo.scenes if s.name == "scene3")
    world = world_of(demo)
    for x, y, _ in world.initial_poses:
        assert math.hypot(x - scene.x, y - scene.y) < demo.scene_radius
    # one row: every robot within radio range of every other
    xs, ys = zip(*((x, y) for x, y, _ in world.initial_poses), strict=True)
    assert math.hypot(max(xs) - min(xs), max(ys) - min(ys)) < demo.comm_range
