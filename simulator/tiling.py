"""Larger swarms at the thesis's density: tile the thesis arena.

``tiled_scenario(base, n_robots)`` lays ``n_robots / base.n_robots`` copies of ``base`` side by
side (1 x 1, 2 x 1, 2 x 2, 4 x 2, ...: columns first, at most twice as many columns as rows).
Every tile keeps its interior walls, scenes (renamed ``<tile>:<scene>``, descriptors made
unique the same way) and initial poses shifted by the tile's offset; the outer walls enclose
the whole grid and no wall separates neighbouring tiles, so robots, walls and scenes per square
metre stay those of ``base``.
"""

from __future__ import annotations

import math

from contracts.se2 import Pose2
from simulator.errors import ScenarioError
from simulator.scenario import Scenario, SceneSpec, Segment


def tile_grid(tiles: int) -> tuple[int, int]:
    """``(columns, rows)`` for a power-of-two ``tiles``: ``rows = 2^floor(log2(tiles) / 2)``,
    so 1 -> 1x1, 2 -> 2x1, 4 -> 2x2, 8 -> 4x2, 16 -> 4x4."""
    if tiles < 1 or tiles & (tiles - 1):
        raise ScenarioError(f"the tile count must be a power of two, got {tiles}")
    rows = 1 << (int(math.log2(tiles)) // 2)
    return tiles // rows, rows


def tiled_scenario(base: Scenario, n_robots: int) -> Scenario:
    """``base`` tiled to hold ``n_robots`` (a power-of-two multiple of ``base.n_robots``)."""
    if n_robots == base.n_robots:
        return base
    if n_robots % base.n_robots:
        raise ScenarioError(
            f"n_robots {n_robots} must be a multiple of the base scenario's {base.n_robots}"
        )
    if not base.initial_poses:
        raise ScenarioError("tiling needs a base scenario with explicit initial_poses")
    columns, rows = tile_grid(n_robots // base.n_robots)
    x0, y0, x1, y1 = base.arena
    width, height = x1 - x0, y1 - y0
    walls: list[Segment] = []
    scenes: list[SceneSpec] = []
    poses: list[Pose2] = []
    for row in range(rows):
        for col in range(columns):
            tile = row * columns + col
            dx, dy = col * width, row * height
            walls.extend((ax + dx, ay + dy, bx + dx, by + dy) for ax, ay, bx, by in base.walls)
            scenes.extend(
                SceneSpec(f"t{tile}:{s.name}", s.x + dx, s.y + dy, f"t{tile}:{s.descriptor}")
                for s in base.scenes
            )
            poses.extend((x + dx, y + dy, th) for x, y, th in base.initial_poses)
    return base.with_overrides(
        name=f"{base.name}-x{columns * rows}",
        n_robots=n_robots,
        arena=(x0, y0, x0 + columns * width, y0 + rows * height),
        walls=tuple(walls),
        scenes=tuple(scenes),
        initial_poses=tuple(poses),
    )
