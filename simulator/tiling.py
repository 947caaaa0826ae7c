"""Larger swarms at the thesis's density: tile the thesis arena.

``tiled_scenario(base, n_robots)`` lays ``n_robots / base.n_robots`` copies of ``base`` side by
side (1 x 1, 2 x 1, 2 x 2, 4 x 2, ...: columns first, at most twice as many columns as rows).
Every tile keeps its interior walls, scenes (renamed ``<tile>:<scene>``, descriptors made
unique the same way) and initial poses shifted by the tile's offset; the outer walls enclose
the whole grid and no wall separates neighbouring tiles, so robots, walls and scenes per square
metre stay those of ``base``. A base without starting poses gives a tiled scenario without them
(seeded random placement over the whole grid).

``laid_out(base, n_robots, layout)`` holds any robot count: the smallest such grid, with the
first ``n_robots`` tiled starting poses or seeded random placement (``bftslam swarm --robots``).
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


LAYOUTS = ("tiled", "random")
"""How ``laid_out`` places ``n`` robots: the base's starting poses, tiled; or seeded random."""


def laid_out(base: Scenario, n_robots: int, layout: str = "tiled") -> tuple[Scenario, str]:
    """``base`` holding ``n_robots``, and one line saying how the robots were placed.

    The arena is ``base``'s tiled ``t`` times, ``t`` the smallest power of two with
    ``t * base.n_robots >= n_robots`` (1 when ``n_robots <= base.n_robots``), so the density of
    walls and scenes is ``base``'s. ``tiled``: the first ``n_robots`` of the tiled starting
    poses (all of them, exactly the experiment suites' layout, when ``n_robots`` is
    ``t * base.n_robots``). ``random``: seeded random placement in free space of that arena
    (the simulator's placement for a scenario without ``initial_poses``), as is any base that
    has no starting poses. Raises ``ScenarioError``.
    """
    if layout not in LAYOUTS:
        raise ScenarioError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if n_robots < 1:
        raise ScenarioError(f"n_robots must be >= 1, got {n_robots}")
    if n_robots == base.n_robots and (layout == "tiled" or not base.initial_poses):
        placed = "its starting poses" if base.initial_poses else "seeded random placement"
        return base, f"{base.name}: {n_robots} robots, {placed}"
    tiles = 1
    while tiles * base.n_robots < n_robots:
        tiles *= 2
    grid = tiled_scenario(base, tiles * base.n_robots)
    if layout == "random" or not base.initial_poses:
        return (
            grid.with_overrides(n_robots=n_robots, initial_poses=()),
            f"{base.name}: {n_robots} robots, seeded random placement{_grid_text(tiles)}",
        )
    if n_robots == grid.n_robots:
        placed = f"its {base.n_robots} starting poses in every tile (the experiment suites' layout)"
    else:
        placed = f"the first {n_robots} of its {grid.n_robots} starting poses"
    return (
        grid.with_overrides(n_robots=n_robots, initial_poses=grid.initial_poses[:n_robots]),
        f"{base.name}: {n_robots} robots{_grid_text(tiles)}, {placed}",
    )


def _grid_text(tiles: int) -> str:
    if tiles == 1:
        return ""
    columns, rows = tile_grid(tiles)
    return f" in the arena tiled {columns} x {rows}"
