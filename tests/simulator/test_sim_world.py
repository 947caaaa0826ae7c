"""The pymunk world: robots stay inside the arena, out of walls and apart from each other."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from simulator.scenario import Scenario, default_scenario
from simulator.simulation import Simulation
from simulator.world import World, disc_cast_distance, outer_walls, point_segment_distance


def _trace(sc: Scenario, seed: int, seconds: float) -> tuple[World, npt.NDArray[np.float64]]:
    """Run the world alone; return it and the positions, shape (steps + 1, n_robots, 2)."""
    sim = Simulation(sc, seed)
    world = sim.world
    steps = round(seconds / sc.dt)
    xy = np.empty((steps + 1, world.n, 2))
    xy[0] = np.column_stack([world.x, world.y])
    for k in range(1, steps + 1):
        world.step()
        xy[k] = np.column_stack([world.x, world.y])
    return world, xy


def _wall_clearance(xy: npt.NDArray[np.float64], sc: Scenario) -> npt.NDArray[np.float64]:
    """Distance of every point in ``xy`` (..., 2) to the nearest wall surface."""
    segs = np.array(outer_walls(sc.arena) + tuple(sc.walls))
    a, b = segs[:, :2], segs[:, 2:]
    d = b - a
    p = xy[..., None, :]
    s = np.clip(np.sum((p - a) * d, axis=-1) / np.sum(d * d, axis=-1), 0.0, 1.0)
    closest = a + s[..., None] * d
    return np.min(np.linalg.norm(p - closest, axis=-1), axis=-1) - sc.wall_thickness / 2


def _check_safe(world: World, xy: npt.NDArray[np.float64], sc: Scenario) -> None:
    r = sc.robot_radius
    x0, y0, x1, y1 = sc.arena
    assert np.all((xy[..., 0] > x0 + r) & (xy[..., 0] < x1 - r))
    assert np.all((xy[..., 1] > y0 + r) & (xy[..., 1] < y1 - r))
    assert float(np.min(_wall_clearance(xy, sc))) >= r - 1e-9
    if sc.robots_are_obstacles:
        diff = xy[:, :, None, :] - xy[:, None, :, :]
        dist = np.linalg.norm(diff, axis=-1)
        dist[:, np.arange(world.n), np.arange(world.n)] = np.inf
        assert float(np.min(dist)) >= 2 * r - 1e-9


def test_robots_stay_in_free_space_for_600_s() -> None:
    sc = default_scenario()
    world, xy = _trace(sc, seed=0, seconds=600.0)
    _check_safe(world, xy, sc)
    # They actually move and turn at walls.
    assert all(d > 0.5 * sc.forward_speed * 600.0 for d in world.odometer)
    assert all(n > 3 for n in world.turn_count)
    assert math.isclose(
        float(np.linalg.norm(xy[1, 0] - xy[0, 0])), sc.forward_speed * sc.dt, rel_tol=1e-9
    )


@pytest.mark.parametrize(
    "overrides",
    [
        {"initial_poses": (), "seed": 11},
        {"robots_are_obstacles": False, "turn_direction": "left"},
        {"n_robots": 16, "initial_poses": (), "robot_radius": 0.3},
    ],
)
def test_variants_stay_in_free_space(overrides: dict[str, object]) -> None:
    sc = default_scenario().with_overrides(**overrides)
    world, xy = _trace(sc, seed=sc.seed, seconds=300.0)
    _check_safe(world, xy, sc)


def test_random_placement_is_seeded() -> None:
    sc = default_scenario().with_overrides(initial_poses=())
    assert Simulation(sc, 5).true_initial_poses == Simulation(sc, 5).true_initial_poses
    assert Simulation(sc, 5).true_initial_poses != Simulation(sc, 6).true_initial_poses


def test_turn_times_follow_the_scenario() -> None:
    sc = default_scenario()
    world = Simulation(sc, 2).world
    times = []
    for _ in range(200):
        world._start_turn(0)
        times.append(world.turn_remaining[0])
    assert sc.turn_time_min <= min(times) and max(times) <= sc.turn_time_max
    assert abs(float(np.mean(times)) - 3.005) < 0.5


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-math.pi, math.pi),
    st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)),
    st.floats(0.05, 0.6),
)
def test_disc_cast_matches_brute_force(
    px: float, py: float, heading: float, seg: tuple[float, float, float, float], radius: float
) -> None:
    hx, hy = math.cos(heading), math.sin(heading)
    got = disc_cast_distance(px, py, hx, hy, seg, radius)
    steps = np.arange(0.0, 8.0, 1e-3)
    pts = np.column_stack([px + steps * hx, py + steps * hy])
    dist = _wall_clearance_to(pts, seg)
    assume(abs(float(dist[0]) - radius) > 1e-6)  # exact tangency at the start is ambiguous
    assume(abs(float(dist.min()) - radius) > 1e-4)  # so is a path that only grazes the wall
    touching = steps[dist < radius - 1e-6]
    if touching.size == 0:
        assert got > 8.0 - 2e-3
    else:
        assert abs(got - float(touching[0])) <= 2e-3
    assert math.isclose(point_segment_distance(px, py, seg), float(dist[0]), abs_tol=1e-9)


def _wall_clearance_to(
    pts: npt.NDArray[np.float64], seg: tuple[float, ...]
) -> npt.NDArray[np.float64]:
    a, b = np.array(seg[:2]), np.array(seg[2:])
    d = b - a
    length2 = float(d @ d)
    s = np.zeros(len(pts)) if length2 == 0 else np.clip((pts - a) @ d / length2, 0.0, 1.0)
    return np.linalg.norm(pts - (a + s[:, None] * d), axis=1)
