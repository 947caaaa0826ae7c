"""The physical world: a pymunk space with static walls and kinematic circular robots.

Control is the thesis's random walk (brief sec. 2): drive forward at ``forward_speed`` until an
obstacle is within ``wall_detection_distance`` ahead of the robot's front, then turn in place at
``turn_rate`` for a time drawn from ``U[turn_time_min, turn_time_max]`` (seeded
``numpy.random.Generator`` per robot), then drive again.

Safety invariants (tested): a robot's disc never intersects a wall nor another robot's disc.

- Walls: at the start of each forward leg an exact swept-disc cast (``disc_cast_distance``:
  the robot's disc along its heading against every wall capsule) gives the free distance ``c``
  before first contact; the robot only moves while ``c > wall_detection_distance >=
  forward_speed * dt``, so it never reaches the contact. (pymunk's thick
  ``Space.segment_query`` is not used for this: Chipmunk tests a segment's flat face before its
  end caps and misses the cap when the query starts within the inflated radius of the
  segment's supporting line, e.g. a robot driving past the end of a wall.)
- Robots: a forward robot ``i`` is blocked when another robot's centre lies within
  ``2 r + v dt`` of the segment from its centre to ``wall_detection_distance`` ahead. Both robots
  move at most ``v dt`` per step, so their distance stays ``>= 2 r``.

Robots are pymunk kinematic bodies: their velocities are set at decision time and
``Space.step(dt)`` integrates them (exact for straight lines and turns in place).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pymunk

from contracts.se2 import Pose2, wrap_angle
from simulator.errors import ScenarioError
from simulator.scenario import Scenario, Segment

WALL_CATEGORY = 0b01
ROBOT_CATEGORY = 0b10
WALL_FILTER = pymunk.ShapeFilter(categories=WALL_CATEGORY, mask=WALL_CATEGORY)

FORWARD = 0
TURNING = 1


def outer_walls(arena: tuple[float, float, float, float]) -> tuple[Segment, ...]:
    """The four outer wall segments of an axis-aligned ``arena``."""
    x0, y0, x1, y1 = arena
    return ((x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0))


def disc_cast_distance(
    px: float, py: float, hx: float, hy: float, seg: Segment, radius: float
) -> float:
    """Distance ``s >= 0`` along the unit direction ``(hx, hy)`` at which a point starting at
    ``(px, py)`` first touches the capsule of ``seg`` inflated by ``radius``; ``inf`` if never,
    ``0`` if it starts inside.

    Equivalent to casting a disc of radius ``r_disc`` against a wall of half-thickness
    ``r_wall`` with ``radius = r_disc + r_wall``. Candidates: the two end circles
    (``|p + s h - c|^2 = radius^2``, smallest root) and, when ``p`` is outside the slab of the
    supporting line, the near side face ``(p - a) . n + s (h . n) = +-radius`` clipped to the
    segment's extent.
    """
    x1, y1, x2, y2 = seg
    ux, uy = x2 - x1, y2 - y1
    length = math.hypot(ux, uy)
    best = math.inf
    r2 = radius * radius
    for cx, cy in ((x1, y1), (x2, y2)):
        ox, oy = px - cx, py - cy
        c = ox * ox + oy * oy - r2
        if c <= 0:
            return 0.0
        b = ox * hx + oy * hy
        disc = b * b - c
        if b < 0 and disc >= 0:
            best = min(best, -b - math.sqrt(disc))
    if length == 0:
        return best
    ux, uy = ux / length, uy / length
    nx, ny = -uy, ux
    d0 = (px - x1) * nx + (py - y1) * ny
    along0 = (px - x1) * ux + (py - y1) * uy
    if abs(d0) < radius:
        return 0.0 if 0 <= along0 <= length else best
    hn = hx * nx + hy * ny
    target = radius if d0 > 0 else -radius
    if hn != 0:
        s = (target - d0) / hn
        if s >= 0 and 0 <= along0 + s * (hx * ux + hy * uy) <= length:
            best = min(best, s)
    return best


def point_segment_distance(px: float, py: float, seg: Segment) -> float:
    """Euclidean distance from point ``(px, py)`` to segment ``seg``."""
    x1, y1, x2, y2 = seg
    dx, dy = x2 - x1, y2 - y1
    length2 = dx * dx + dy * dy
    s = 0.0 if length2 == 0 else max(0.0, min(1.0, ((px - x1) * dx + (py - y1) * dy) / length2))
    return math.hypot(px - (x1 + s * dx), py - (y1 + s * dy))


VECTOR_PAIRS_FROM = 16
"""Robots from which pairwise distances are computed with numpy rather than a loop."""


def pair_distances2(xs: Sequence[float], ys: Sequence[float]) -> np.ndarray:
    """``d[i, j] = (x_j - x_i)^2 + (y_j - y_i)^2``, shape ``(n, n)``."""
    x, y = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    dx, dy = x[None, :] - x[:, None], y[None, :] - y[:, None]
    return dx * dx + dy * dy


class World:
    """Walls and robots of a scenario; ``step()`` advances the random walk by ``dt``.

    ``rngs``: one seeded generator per robot (turn times and directions; random initial
    placement uses ``placement_rng``). Current true poses are in ``x``, ``y``, ``theta``
    (lists of length ``n_robots``, theta wrapped to ``(-pi, pi]``); ``odometer`` holds the
    path length driven and ``turned`` the absolute angle turned by each robot since start.
    """

    def __init__(
        self,
        scenario: Scenario,
        rngs: Sequence[np.random.Generator],
        placement_rng: np.random.Generator | None = None,
    ) -> None:
        sc = scenario
        if len(rngs) != sc.n_robots:
            raise ValueError("need one generator per robot")
        if sc.wall_detection_distance < sc.forward_speed * sc.dt:
            raise ScenarioError("wall_detection_distance must be >= forward_speed * dt")
        self.scenario = sc
        self.rngs = list(rngs)
        self.n = sc.n_robots
        self.dt = sc.dt
        self.space = pymunk.Space()
        self.wall_segments: tuple[Segment, ...] = outer_walls(sc.arena) + tuple(sc.walls)
        half = sc.wall_thickness / 2
        for x1, y1, x2, y2 in self.wall_segments:
            shape = pymunk.Segment(self.space.static_body, (x1, y1), (x2, y2), half)
            shape.filter = WALL_FILTER
            self.space.add(shape)

        poses = list(sc.initial_poses) or self._random_poses(placement_rng)
        self._check_poses(poses)
        self.bodies: list[pymunk.Body] = []
        for i, (px, py, pt) in enumerate(poses):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = (px, py)
            body.angle = pt
            disc = pymunk.Circle(body, sc.robot_radius)
            disc.filter = pymunk.ShapeFilter(
                group=i + 1, categories=ROBOT_CATEGORY, mask=pymunk.ShapeFilter.ALL_MASKS()
            )
            self.space.add(body, disc)
            self.bodies.append(body)
        self.x = [float(p[0]) for p in poses]
        self.y = [float(p[1]) for p in poses]
        self.theta = [wrap_angle(float(p[2])) for p in poses]
        self._angle = [float(p[2]) for p in poses]
        self.initial_poses: tuple[Pose2, ...] = tuple(
            (self.x[i], self.y[i], self.theta[i]) for i in range(self.n)
        )
        self.mode = [FORWARD] * self.n
        self.turn_remaining = [0.0] * self.n
        self.turn_sign = [1.0] * self.n
        self.odometer = [0.0] * self.n
        self.turned = [0.0] * self.n
        self._contact: list[float | None] = [None] * self.n
        self.turn_count = [0] * self.n

    # -- geometry ------------------------------------------------------------------------------

    def pose(self, i: int) -> Pose2:
        """True world pose of robot ``i``."""
        return (self.x[i], self.y[i], self.theta[i])

    def wall_clearance(self, x: float, y: float) -> float:
        """Distance from ``(x, y)`` to the nearest wall surface (negative inside a wall)."""
        half = self.scenario.wall_thickness / 2
        return min(point_segment_distance(x, y, s) for s in self.wall_segments) - half

    def inside_arena(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether ``(x, y)`` lies inside the outer walls by at least ``margin``."""
        x0, y0, x1, y1 = self.scenario.arena
        return x0 + margin <= x <= x1 - margin and y0 + margin <= y <= y1 - margin

    def free_distance(self, i: int) -> float:
        """Distance robot ``i`` can drive straight ahead before its disc touches a wall."""
        x, y, t = self.x[i], self.y[i], self._angle[i]
        hx, hy = math.cos(t), math.sin(t)
        radius = self.scenario.robot_radius + self.scenario.wall_thickness / 2
        return min(disc_cast_distance(x, y, hx, hy, s, radius) for s in self.wall_segments)

    def _robot_ahead(self, i: int, near: Sequence[int]) -> bool:
        sc = self.scenario
        reach = sc.wall_detection_distance
        limit = 2 * sc.robot_radius + sc.forward_speed * sc.dt
        xi, yi, t = self.x[i], self.y[i], self._angle[i]
        hx, hy = math.cos(t), math.sin(t)
        for j in near:
            dx, dy = self.x[j] - xi, self.y[j] - yi
            s = dx * hx + dy * hy
            if s <= 0:
                continue
            s = min(s, reach)
            if math.hypot(dx - s * hx, dy - s * hy) < limit:
                return True
        return False

    # -- control -------------------------------------------------------------------------------

    def _start_turn(self, i: int) -> None:
        sc = self.scenario
        rng = self.rngs[i]
        self.mode[i] = TURNING
        self.turn_remaining[i] = float(rng.uniform(sc.turn_time_min, sc.turn_time_max))
        if sc.turn_direction == "random":
            self.turn_sign[i] = 1.0 if rng.random() < 0.5 else -1.0
        else:
            self.turn_sign[i] = 1.0 if sc.turn_direction == "left" else -1.0
        self._contact[i] = None
        self.turn_count[i] += 1

    def step(self) -> None:
        """Advance every robot by ``dt``: decide each command, then ``Space.step(dt)``."""
        sc = self.scenario
        dt = self.dt
        v = sc.forward_speed
        reach = sc.wall_detection_distance
        near: list[list[int]] = [[] for _ in range(self.n)]
        if sc.robots_are_obstacles and self.n >= VECTOR_PAIRS_FROM:
            radius2 = (reach + 2 * sc.robot_radius + 2 * v * dt) ** 2
            close = pair_distances2(self.x, self.y) < radius2
            np.fill_diagonal(close, False)
            near = [np.flatnonzero(row).tolist() for row in close]
        elif sc.robots_are_obstacles:
            radius2 = (reach + 2 * sc.robot_radius + 2 * v * dt) ** 2
            for i in range(self.n):
                for j in range(i + 1, self.n):
                    dx, dy = self.x[j] - self.x[i], self.y[j] - self.y[i]
                    if dx * dx + dy * dy < radius2:
                        near[i].append(j)
                        near[j].append(i)
        moved = [0.0] * self.n
        rotated = [0.0] * self.n
        for i in range(self.n):
            body = self.bodies[i]
            if self.mode[i] == FORWARD:
                contact = self._contact[i]
                if contact is None:
                    contact = self._contact[i] = self.free_distance(i)
                if contact <= reach or (near[i] and self._robot_ahead(i, near[i])):
                    self._start_turn(i)
                else:
                    t = self._angle[i]
                    body.velocity = (v * math.cos(t), v * math.sin(t))
                    body.angular_velocity = 0.0
                    self._contact[i] = contact - v * dt
                    moved[i] = v * dt
                    continue
            # turning in place
            step_time = min(dt, self.turn_remaining[i])
            omega = self.turn_sign[i] * sc.turn_rate * step_time / dt
            body.velocity = (0.0, 0.0)
            body.angular_velocity = omega
            rotated[i] = abs(omega) * dt
            self.turn_remaining[i] -= dt
            if self.turn_remaining[i] <= 1e-12:
                self.mode[i] = FORWARD
                self._contact[i] = None
        self.space.step(dt)
        for i, body in enumerate(self.bodies):
            px, py = body.position
            self.x[i] = px
            self.y[i] = py
            self._angle[i] = body.angle
            self.theta[i] = wrap_angle(body.angle)
            self.odometer[i] += moved[i]
            self.turned[i] += rotated[i]

    # -- placement -----------------------------------------------------------------------------

    def _random_poses(self, rng: np.random.Generator | None) -> list[Pose2]:
        if rng is None:
            raise ValueError("random placement needs a placement_rng")
        sc = self.scenario
        x0, y0, x1, y1 = sc.arena
        clearance = sc.robot_radius + sc.wall_detection_distance
        poses: list[Pose2] = []
        for _ in range(10000 * self.n):
            if len(poses) == self.n:
                break
            x = float(rng.uniform(x0, x1))
            y = float(rng.uniform(y0, y1))
            theta = float(rng.uniform(-math.pi, math.pi))
            if self.wall_clearance(x, y) < clearance:
                continue
            if any(math.hypot(x - p[0], y - p[1]) < 4 * sc.robot_radius + 0.5 for p in poses):
                continue
            poses.append((x, y, theta))
        if len(poses) < self.n:
            raise ScenarioError("cannot place the robots: the arena is too crowded")
        return poses

    def _check_poses(self, poses: Sequence[Pose2]) -> None:
        r = self.scenario.robot_radius
        for i, (x, y, _) in enumerate(poses):
            if not self.inside_arena(x, y, r) or self.wall_clearance(x, y) <= r:
                raise ScenarioError(f"initial_poses[{i}] overlaps a wall or lies outside")
            for j in range(i):
                if math.hypot(x - poses[j][0], y - poses[j][1]) <= 2 * r:
                    raise ScenarioError(f"initial_poses[{i}] overlaps initial_poses[{j}]")
