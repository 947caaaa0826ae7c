"""Fault schedules: what breaks in a run and when. Pure, validated value types.

A schedule is a ``[[fault]]`` array of tables, in a fault file or in a scenario file that
carries one (times are simulated seconds)::

    [[fault]]
    t = 200.0
    action = "partition"
    groups = [[0, 1, 2, 3], [4, 5, 6, 7]]

    [[fault]]
    t = 500.0
    action = "heal"

Actions and their keys:

- ``kill`` ``robots = [3]``: the nodes stop at once (SIGKILL for a process); whatever they had not
  persisted is gone.
- ``restart`` ``robots = [3]``: the killed nodes start again from their data directories.
- ``partition`` ``groups = [[...], ...]``: links between robots of different groups are cut,
  regardless of range; every robot is in exactly one group.
- ``drop`` ``share = 0.2``: that share of node-to-node messages is lost (``0`` stops dropping).
- ``delay`` ``delay_s = 2.0``: node-to-node messages arrive that much later (``0`` stops;
  at most an hour).
- ``heal``: ends the partition, the drop and the delay (killed nodes stay down until restarted).

Events at the same time apply in file order. ``FaultSchedule.state_at(t)`` folds every event with
``event.t <= t`` into a ``FaultState``; ``FaultCursor`` is the one interpreter that walks a
schedule forward as a run's clock advances (the simulator, the in-process swarm's
``bftslam.inprocess._Faults`` and the process swarm's ``bftslam.swarm_faults.FaultRunner`` each
drive one and only carry out what its events mean for them). Every problem raises
``FaultError`` (a ``ScenarioError``) with one line naming the file, the fault's index and the
key.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Literal

from node.messages import MAX_DELAY_S  # proximity graphs carry the delay
from simulator.errors import ScenarioError

Action = Literal["kill", "restart", "partition", "heal", "drop", "delay"]
ACTIONS: tuple[Action, ...] = ("kill", "restart", "partition", "heal", "drop", "delay")
_KEYS: dict[str, frozenset[str]] = {
    "kill": frozenset({"robots"}),
    "restart": frozenset({"robots"}),
    "partition": frozenset({"groups"}),
    "heal": frozenset(),
    "drop": frozenset({"share"}),
    "delay": frozenset({"delay_s"}),
}
MAX_EVENTS = 10_000
MAX_ROBOT = 0xFFFF
DUE_SLACK_S = 1e-9
"""An event at ``t`` is due at any clock reading ``>= t - DUE_SLACK_S`` (simulated steps add
``dt`` in floating point, so step ``k`` may read a hair below ``k * dt``)."""


class FaultError(ScenarioError):
    """An invalid fault schedule; the message names the file, the fault and the key."""


@dataclass(frozen=True, slots=True)
class FaultEvent:
    """One fault at simulated time ``t`` (s). ``robots`` for kill/restart, ``groups`` for
    partition, ``share`` in ``[0, 1)`` for drop, ``delay_s >= 0`` for delay."""

    t: float
    action: Action
    robots: tuple[int, ...] = ()
    groups: tuple[tuple[int, ...], ...] = ()
    share: float = 0.0
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise FaultError(f"key 'action' must be one of {', '.join(ACTIONS)}")
        if not (math.isfinite(self.t) and self.t >= 0):
            raise FaultError("key 't' must be a finite number >= 0")
        if self.action in ("kill", "restart"):
            if not self.robots or len(set(self.robots)) != len(self.robots):
                raise FaultError("key 'robots' must list distinct robot ids")
        elif self.robots:
            raise FaultError(f"key 'robots' is not used by {self.action}")
        if self.action == "partition":
            members = [r for g in self.groups for r in g]
            if len(self.groups) < 2 or any(not g for g in self.groups):
                raise FaultError("key 'groups' must hold at least two non-empty groups")
            if len(set(members)) != len(members):
                raise FaultError("key 'groups': a robot is in more than one group")
        elif self.groups:
            raise FaultError(f"key 'groups' is not used by {self.action}")
        if any(
            not 0 <= r <= MAX_ROBOT for r in (*self.robots, *(r for g in self.groups for r in g))
        ):
            raise FaultError(f"robot ids must be in 0..{MAX_ROBOT}")
        if not (math.isfinite(self.share) and 0 <= self.share < 1):
            raise FaultError("key 'share' must be a number in [0, 1)")
        if self.share and self.action != "drop":
            raise FaultError(f"key 'share' is not used by {self.action}")
        if not (math.isfinite(self.delay_s) and 0 <= self.delay_s <= MAX_DELAY_S):
            raise FaultError(f"key 'delay_s' must be a number in [0, {MAX_DELAY_S:g}]")
        if self.delay_s and self.action != "delay":
            raise FaultError(f"key 'delay_s' is not used by {self.action}")

    def describe(self) -> dict[str, Any]:
        """The event as JSON (only the keys its action uses)."""
        out: dict[str, Any] = {"t": self.t, "action": self.action}
        if self.action in ("kill", "restart"):
            out["robots"] = list(self.robots)
        elif self.action == "partition":
            out["groups"] = [list(g) for g in self.groups]
        elif self.action == "drop":
            out["share"] = self.share
        elif self.action == "delay":
            out["delay_s"] = self.delay_s
        return out


@dataclass(frozen=True, slots=True)
class FaultState:
    """The faults in force at one instant: partition ``groups`` (empty: none), the ``drop``
    share, the ``delay_s`` and the robots that are ``down``."""

    groups: tuple[frozenset[int], ...] = ()
    drop: float = 0.0
    delay_s: float = 0.0
    down: frozenset[int] = frozenset()

    def linked(self, a: int, b: int) -> bool:
        """True when the partition (if any) lets robots ``a`` and ``b`` talk."""
        if not self.groups:
            return True
        return any(a in g and b in g for g in self.groups)

    @property
    def healthy(self) -> bool:
        """No partition, no drop, no delay and nobody down."""
        return not (self.groups or self.drop or self.delay_s or self.down)

    def apply(self, event: FaultEvent) -> FaultState:
        """The state after ``event``; ``FaultError`` when a kill/restart does not fit."""
        if event.action == "kill":
            if self.down & set(event.robots):
                raise FaultError(f"kill at t={event.t:g}: a robot in {list(event.robots)} is down")
            return replace(self, down=self.down | set(event.robots))
        if event.action == "restart":
            if not set(event.robots) <= self.down:
                raise FaultError(
                    f"restart at t={event.t:g}: a robot in {list(event.robots)} is not down"
                )
            return replace(self, down=self.down - set(event.robots))
        if event.action == "partition":
            return replace(self, groups=tuple(frozenset(g) for g in event.groups))
        if event.action == "drop":
            return replace(self, drop=event.share)
        if event.action == "delay":
            return replace(self, delay_s=event.delay_s)
        return FaultState(down=self.down)  # heal


@dataclass(frozen=True, slots=True)
class FaultSchedule:
    """Events by time (stable: same-time events keep their file order); ``source`` names the
    file in errors. Kills and restarts must alternate per robot (checked on construction)."""

    events: tuple[FaultEvent, ...] = ()
    source: str = "<faults>"

    def __post_init__(self) -> None:
        ordered = tuple(sorted(self.events, key=lambda e: e.t))
        object.__setattr__(self, "events", ordered)
        if len(ordered) > MAX_EVENTS:
            raise FaultError(f"{self.source}: more than {MAX_EVENTS} faults")
        state = FaultState()
        for event in ordered:
            try:
                state = state.apply(event)
            except FaultError as exc:
                raise FaultError(f"{self.source}: {exc}") from None

    def __bool__(self) -> bool:
        return bool(self.events)

    def __len__(self) -> int:
        return len(self.events)

    @property
    def actions(self) -> frozenset[str]:
        """The actions the schedule uses."""
        return frozenset(e.action for e in self.events)

    def killed(self) -> frozenset[int]:
        """Robots that some ``kill`` stops."""
        return frozenset(r for e in self.events if e.action == "kill" for r in e.robots)

    def check(self, n_robots: int) -> FaultSchedule:
        """Return self when every robot id is below ``n_robots`` and every partition covers
        robots ``0 .. n_robots - 1`` exactly once; else ``FaultError``."""
        everyone = set(range(n_robots))
        for i, e in enumerate(self.events):
            members = {r for g in e.groups for r in g} | set(e.robots)
            if not members <= everyone:
                raise FaultError(
                    f"{self.source}: fault {i} ({e.action} at t={e.t:g}): "
                    f"robot {max(members - everyone)} is not in a swarm of {n_robots}"
                )
            if e.action == "partition" and members != everyone:
                raise FaultError(
                    f"{self.source}: fault {i} (partition at t={e.t:g}): key 'groups' must hold "
                    f"every robot 0..{n_robots - 1} (missing {min(everyone - members)})"
                )
        return self

    def state_at(self, t: float) -> FaultState:
        """The faults in force at simulated time ``t`` (events with ``event.t <= t`` applied)."""
        state = FaultState()
        for event in self.events:
            if event.t > t:
                break
            state = state.apply(event)
        return state

    def due(self, after: float, upto: float) -> tuple[FaultEvent, ...]:
        """Events with ``after < t <= upto``, in order (``after = -inf`` includes ``t = 0``)."""
        return tuple(e for e in self.events if after < e.t <= upto)

    def describe(self) -> list[dict[str, Any]]:
        """The schedule as JSON (one object per event)."""
        return [e.describe() for e in self.events]


class FaultCursor:
    """A schedule walked forward in time: ``advance(t)`` yields each event due by ``t`` that was
    not yet yielded, in order, and folds it into ``state`` once the consumer has carried it out
    (so the consumer sees the state from before the event while it acts on it)."""

    def __init__(self, schedule: FaultSchedule) -> None:
        self.schedule = schedule
        self.state = FaultState()
        self._next = 0

    def advance(self, t: float) -> Iterator[FaultEvent]:
        """The events with ``event.t <= t`` (``DUE_SLACK_S``) not yet yielded."""
        events = self.schedule.events
        while self._next < len(events) and events[self._next].t <= t + DUE_SLACK_S:
            event = events[self._next]
            yield event
            self.state = self.state.apply(event)
            self._next += 1

    def catch_up(self, t: float) -> FaultState:
        """Fold every event due by ``t`` into ``state`` without acting on them; the state."""
        for _ in self.advance(t):
            pass
        return self.state

    @property
    def pending(self) -> tuple[FaultEvent, ...]:
        """The events not yet yielded, in order."""
        return self.schedule.events[self._next :]


# -- TOML ------------------------------------------------------------------------------------


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FaultError(f"key {key!r} must be a number")
    if not -1e308 < value < 1e308:
        raise FaultError(f"key {key!r} must be finite")
    return float(value)


def _ids(value: Any, key: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) for v in value
    ):
        raise FaultError(f"key {key!r} must be a list of robot ids")
    return tuple(value)


def _event(table: Any) -> FaultEvent:
    if not isinstance(table, dict):
        raise FaultError("must be a table {t, action, ...}")
    action = table.get("action")
    if not isinstance(action, str) or action not in ACTIONS:
        raise FaultError(f"key 'action' must be one of {', '.join(ACTIONS)}")
    if "t" not in table:
        raise FaultError("key 't' (simulated seconds) is required")
    allowed = _KEYS[action]
    unknown = set(table) - allowed - {"t", "action"}
    if unknown:
        raise FaultError(f"unknown key {sorted(unknown)[0]!r} for {action}")
    missing = allowed - set(table)
    if missing:
        raise FaultError(f"key {sorted(missing)[0]!r} is required by {action}")
    groups = table.get("groups", [])
    if not isinstance(groups, list):
        raise FaultError("key 'groups' must be a list of lists of robot ids")
    return FaultEvent(
        t=_number(table["t"], "t"),
        action=action,
        robots=_ids(table.get("robots", []), "robots"),
        groups=tuple(_ids(g, "groups") for g in groups),
        share=_number(table.get("share", 0.0), "share"),
        delay_s=_number(table.get("delay_s", 0.0), "delay_s"),
    )


def faults_from_list(items: Any, source: str = "<faults>") -> FaultSchedule:
    """Build a schedule from a TOML-shaped list of tables; ``FaultError`` naming ``source``."""
    if not isinstance(items, list):
        raise FaultError(f"{source}: key 'fault' must be an array of tables ([[fault]])")
    if len(items) > MAX_EVENTS:
        raise FaultError(f"{source}: more than {MAX_EVENTS} faults")
    events = []
    for i, table in enumerate(items):
        try:
            events.append(_event(table))
        except FaultError as exc:
            raise FaultError(f"{source}: fault {i}: {exc}") from None
    return FaultSchedule(tuple(events), source)


def faults_from_dict(data: dict[str, Any], source: str = "<faults>") -> FaultSchedule:
    """The ``fault`` array of a parsed fault or scenario file (other keys must be scenario
    keys, which are left to ``simulator.scenario``); empty when there is none."""
    from simulator.scenario import Scenario

    known = {f.name for f in fields(Scenario)} | {"fault"}
    unknown = set(data) - known
    if unknown:
        raise FaultError(f"{source}: unknown key {sorted(unknown)[0]!r}")
    return faults_from_list(data.get("fault", []), source)


def _resolve(path: str | Path) -> Path:
    from simulator.scenario import SCENARIOS_DIR

    p = Path(path)
    if not p.exists() and p.suffix == "" and (SCENARIOS_DIR / f"{p}.toml").exists():
        p = SCENARIOS_DIR / f"{p}.toml"
    return p


def load_faults(path: str | Path) -> FaultSchedule:
    """Load the ``[[fault]]`` array of a TOML file (a fault file or a scenario that carries
    faults; a bare name looks in ``simulator/scenarios``). ``FaultError`` naming the file."""
    from simulator.scenario import read_toml  # the scenario module imports this one

    p = _resolve(path)
    return faults_from_dict(read_toml(p, FaultError), str(p))
