"""Scenario: every parameter of a simulated run, with the thesis's defaults.

The arena follows the thesis's Gazebo maze (about 22.5 m x 19.5 m, brief sec. 2): outer walls
at ``x in [-9.25, 13.25]`` and ``y in [-8.75, 10.75]`` (exactly 22.5 m x 19.5 m; the 9 scenes
at x in -8..12, y in -7..9 sit 1.25 m / 1.75 m inside the outer walls) plus 12 interior wall
segments (two broken horizontal walls at ``y = 5`` and ``y = -3`` and six short vertical walls)
that keep at least 2 m clearance around every scene centre and leave every region reachable
through gaps of at least 3 m.

A scenario is loaded from TOML (``load_scenario``); any key may be omitted (default used); an
unknown key, a wrong type or an out-of-range value raises ``ScenarioError`` with a one-line
message naming the file and the key. A ``[[fault]]`` array is the scenario's fault schedule
(``simulator.faults``), not a scenario parameter.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from contracts.se2 import Pose2
from simulator.errors import ScenarioError

Segment = tuple[float, float, float, float]
"""A wall segment ``(x1, y1, x2, y2)`` in metres."""

Arena = tuple[float, float, float, float]
"""Axis-aligned outer walls ``(x_min, y_min, x_max, y_max)`` in metres."""

SCENARIOS_DIR = Path(__file__).parent / "scenarios"


@dataclass(frozen=True, slots=True)
class SceneSpec:
    """A place robots can recognise: ``name``, centre ``(x, y)`` and descriptor text."""

    name: str
    x: float
    y: float
    descriptor: str


def _thesis_scenes() -> tuple[SceneSpec, ...]:
    centres = ((12, 1), (8, 9), (8, -7), (4, 1), (0, 9), (0, -7), (-4, 1), (-8, 9), (-8, -7))
    return tuple(
        SceneSpec(f"scene{i}", float(x), float(y), f"desc-scene{i}-{x:+d}{y:+d}")
        for i, (x, y) in enumerate(centres)
    )


THESIS_WALLS: tuple[Segment, ...] = (
    (-9.25, 5.0, -6.0, 5.0),
    (-2.0, 5.0, 2.0, 5.0),
    (6.0, 5.0, 10.0, 5.0),
    (-6.0, -3.0, -2.0, -3.0),
    (2.0, -3.0, 6.0, -3.0),
    (10.0, -3.0, 13.25, -3.0),
    (-4.0, 7.0, -4.0, 10.75),
    (4.0, 7.0, 4.0, 10.75),
    (-4.0, -8.75, -4.0, -5.0),
    (4.0, -8.75, 4.0, -5.0),
    (0.0, -1.0, 0.0, 3.0),
    (8.0, -1.0, 8.0, 3.0),
)

_HALF_PI = math.pi / 2
THESIS_INITIAL_POSES: tuple[Pose2, ...] = (
    (-7.0, 3.0, 0.0),
    (-2.0, 7.0, -_HALF_PI),
    (6.0, 7.0, math.pi),
    (10.5, 3.5, -_HALF_PI),
    (-7.0, -5.0, _HALF_PI),
    (-2.0, -1.0, 0.0),
    (6.0, -1.0, math.pi),
    (10.5, -5.5, _HALF_PI),
)

# Calibrated by ``bftslam calibrate`` (see simulator/odometry.py and
# docs/simulator.md): 8-robot dead-reckoning APE RMSE over 2400 s ~ 0.87 m.
THESIS_ODOMETRY_ALPHAS: tuple[float, float, float, float] = (3.84e-05, 3.84e-05, 1.28e-05, 3.2e-06)


@dataclass(frozen=True, slots=True)
class Scenario:
    """Every parameter of a run. Units: metres, seconds, radians.

    World: ``arena`` outer walls, interior ``walls`` (segments of thickness
    ``wall_thickness``), ``scenes``. Robots: ``n_robots`` circles of ``robot_radius``
    (TurtleBot3 Waffle ~0.2 m) starting at ``initial_poses`` (empty: seeded random placement).
    Control (random walk): forward at ``forward_speed`` until an obstacle is within
    ``wall_detection_distance`` ahead, then turn in place at ``turn_rate`` for a time drawn
    from ``U[turn_time_min, turn_time_max]`` in ``turn_direction`` ("random", "left",
    "right"); ``robots_are_obstacles`` makes robots avoid each other too.
    Front end: a keyframe every ``keyframe_distance`` travelled or ``keyframe_angle`` turned;
    a scene is seen within ``scene_radius``; robots talk within ``comm_range``;
    ``reanchor_per_visit`` makes every visit to a scene a new anchor keyframe (else only the
    first visit anchors); a robot keeps its ``anchors_per_scene`` latest anchors per scene and a
    rendezvous measures every unmeasured pair of them; ``mutual_loop_closures`` lets both robots
    of a rendezvous propose their measurement (elected orientation first, see
    ``simulator.frontend``).
    Noise: Thrun odometry ``odometry_alphas`` (a1..a4, table 5.6), loop-closure noise
    ``lc_sigma_translation`` / ``lc_sigma_rotation``.
    Stream: ``clock_period_s`` between ``ClockTick`` messages carrying ``clock_speed``;
    a ``ProximityGraph`` on change and at least every ``proximity_period_s``; periodic
    ``GroundTruth`` every ``ground_truth_period_s`` and ``RobotStates`` every
    ``robot_states_period_s`` (0 disables either).
    """

    name: str = "thesis"
    seed: int = 0
    n_robots: int = 8
    dt: float = 0.1
    duration_s: float = 2400.0
    arena: Arena = (-9.25, -8.75, 13.25, 10.75)
    walls: tuple[Segment, ...] = THESIS_WALLS
    wall_thickness: float = 0.1
    scenes: tuple[SceneSpec, ...] = field(default_factory=_thesis_scenes)
    initial_poses: tuple[Pose2, ...] = THESIS_INITIAL_POSES
    robot_radius: float = 0.2
    forward_speed: float = 0.12
    wall_detection_distance: float = 0.5
    turn_rate: float = 1.0
    turn_time_min: float = 0.01
    turn_time_max: float = 6.0
    turn_direction: str = "random"
    robots_are_obstacles: bool = True
    keyframe_distance: float = 0.5
    keyframe_angle: float = 0.5
    scene_radius: float = 2.0
    reanchor_per_visit: bool = True
    anchors_per_scene: int = 3
    mutual_loop_closures: bool = True
    comm_range: float = 4.0
    odometry_alphas: tuple[float, float, float, float] = THESIS_ODOMETRY_ALPHAS
    lc_sigma_translation: float = 0.05
    lc_sigma_rotation: float = 0.01
    clock_period_s: float = 0.1
    clock_speed: float = 1.0
    proximity_period_s: float = 1.0
    ground_truth_period_s: float = 1.0
    robot_states_period_s: float = 0.5

    def __post_init__(self) -> None:
        for key in _POSITIVE:
            if not getattr(self, key) > 0:
                raise ScenarioError(f"{key} must be > 0")
        for key in _NON_NEGATIVE:
            if not getattr(self, key) >= 0:
                raise ScenarioError(f"{key} must be >= 0")
        x0, y0, x1, y1 = self.arena
        if not (x0 < x1 and y0 < y1):
            raise ScenarioError("arena must be [x_min, y_min, x_max, y_max] with min < max")
        if self.turn_time_min > self.turn_time_max:
            raise ScenarioError("turn_time_min must be <= turn_time_max")
        if self.turn_direction not in ("random", "left", "right"):
            raise ScenarioError('turn_direction must be "random", "left" or "right"')
        if self.initial_poses and len(self.initial_poses) != self.n_robots:
            raise ScenarioError(f"initial_poses must hold n_robots ({self.n_robots}) poses or none")
        names = [s.name for s in self.scenes]
        if len(set(names)) != len(names) or any(not 0 < len(n) <= 64 for n in names):
            raise ScenarioError("scenes must have unique names of 1..64 characters")
        if any(len(s.descriptor) > 128 for s in self.scenes):
            raise ScenarioError("scene descriptors must be at most 128 characters")
        if self.n_robots > 0xFFFF:
            raise ScenarioError("n_robots must be at most 65535")

    def with_overrides(self, **changes: Any) -> Scenario:
        """Return a copy with some fields replaced (validated again)."""
        return replace(self, **changes)


_POSITIVE = (
    "n_robots",
    "anchors_per_scene",
    "dt",
    "duration_s",
    "robot_radius",
    "forward_speed",
    "wall_detection_distance",
    "turn_rate",
    "keyframe_distance",
    "keyframe_angle",
    "scene_radius",
    "comm_range",
    "lc_sigma_translation",
    "lc_sigma_rotation",
    "clock_period_s",
    "clock_speed",
    "proximity_period_s",
)
_NON_NEGATIVE = (
    "seed",
    "wall_thickness",
    "turn_time_min",
    "ground_truth_period_s",
    "robot_states_period_s",
)


def default_scenario() -> Scenario:
    """Return the thesis scenario (same as ``simulator/scenarios/thesis.toml``)."""
    return Scenario()


# -- TOML loading ----------------------------------------------------------------------------


class _FieldError(Exception):
    """A value of the wrong type; message completed with the file and key by the loader."""


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _FieldError("must be a number")
    if not -1e308 < value < 1e308:  # NaN, infinities, integers beyond the float range
        raise _FieldError("must be finite")
    return float(value)


def _integer(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _FieldError("must be an integer")
    return value


def _boolean(value: Any) -> bool:
    if not isinstance(value, bool):
        raise _FieldError("must be true or false")
    return value


def _string(value: Any) -> str:
    if not isinstance(value, str):
        raise _FieldError("must be a string")
    return value


def _vector(length: int) -> Callable[[Any], tuple[float, ...]]:
    def parse(value: Any) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != length:
            raise _FieldError(f"must be a list of {length} numbers")
        return tuple(_number(v) for v in value)

    return parse


def _vectors(length: int) -> Callable[[Any], tuple[tuple[float, ...], ...]]:
    item = _vector(length)

    def parse(value: Any) -> tuple[tuple[float, ...], ...]:
        if not isinstance(value, list):
            raise _FieldError(f"must be a list of lists of {length} numbers")
        return tuple(item(v) for v in value)

    return parse


def _scenes(value: Any) -> tuple[SceneSpec, ...]:
    if not isinstance(value, list):
        raise _FieldError("must be an array of tables {name, x, y, descriptor}")
    out = []
    for entry in value:
        if not isinstance(entry, dict) or set(entry) != {"name", "x", "y", "descriptor"}:
            raise _FieldError("entries must be tables with exactly name, x, y, descriptor")
        out.append(
            SceneSpec(
                _string(entry["name"]),
                _number(entry["x"]),
                _number(entry["y"]),
                _string(entry["descriptor"]),
            )
        )
    return tuple(out)


_PARSERS: dict[str, Callable[[Any], Any]] = {
    "name": _string,
    "seed": _integer,
    "n_robots": _integer,
    "arena": _vector(4),
    "walls": _vectors(4),
    "scenes": _scenes,
    "initial_poses": _vectors(3),
    "turn_direction": _string,
    "robots_are_obstacles": _boolean,
    "reanchor_per_visit": _boolean,
    "anchors_per_scene": _integer,
    "mutual_loop_closures": _boolean,
    "odometry_alphas": _vector(4),
}


def scenario_from_dict(data: dict[str, Any], source: str = "<dict>") -> Scenario:
    """Build a ``Scenario`` from a TOML-shaped dict; raise ``ScenarioError`` naming ``source``."""
    known = {f.name for f in fields(Scenario)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key == "fault":
            continue  # the scenario's fault schedule, read by simulator.faults.load_faults
        if key not in known:
            raise ScenarioError(f"{source}: unknown key {key!r}")
        parser = _PARSERS.get(key, _number)
        try:
            kwargs[key] = parser(value)
        except _FieldError as exc:
            raise ScenarioError(f"{source}: key {key!r} {exc}") from None
    try:
        return Scenario(**kwargs)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario TOML file; a bare name (e.g. ``"thesis"``) looks in ``scenarios/``."""
    p = Path(path)
    if not p.exists() and p.suffix == "" and (SCENARIOS_DIR / f"{p}.toml").exists():
        p = SCENARIOS_DIR / f"{p}.toml"
    return scenario_from_dict(read_toml(p, ScenarioError), str(p))


def read_toml(path: Path, error: type[Exception]) -> dict[str, Any]:
    """Parse the TOML file ``path``; any failure (unreadable, not UTF-8, invalid TOML, huge
    integers, deep nesting) raises ``error`` with a one-line message naming the file."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: invalid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not UTF-8 text") from None
    except (ValueError, RecursionError):  # tomllib: huge integers, deep nesting
        raise error(f"{path}: invalid TOML: number too long or nested too deeply") from None
