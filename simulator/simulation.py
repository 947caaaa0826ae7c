"""The steppable, seeded simulation: world + front ends -> an ordered message stream.

``Simulation(scenario, seed)``; each ``step()`` advances the world by ``dt`` and returns the
messages stamped with the new time ``t = k dt`` (the first call also returns the ``t = 0``
messages: every robot's keyframe 0, the first proximity graph, ...). Order within a time:

1. ``ClockTick`` (every ``clock_period_s``)
2. per robot in id order: ``KeyframeMsg``, its ``GroundTruth`` (``keyframe`` set), the
   ``SceneObservation`` of any anchor fixed by that keyframe
3. periodic ``GroundTruth`` of every robot (``keyframe=None``, every ``ground_truth_period_s``)
4. ``ProximityGraph`` (when it changed, and at least every ``proximity_period_s``)
5. ``LoopClosureMeasurement`` of each rendezvous (pairs ascending, scenes in scenario order)
6. ``RobotStates`` (every ``robot_states_period_s``)

Randomness: one ``numpy.random.SeedSequence(seed)`` spawns independent generators for control
(one per robot), odometry (one per robot), loop-closure noise and random placement, so the same
seed gives a bit-identical stream. No global random state.

Faults (``simulator.faults``): while a partition is in force, pairs of robots in different
groups are out of range whatever their distance (no proximity edge, no rendezvous). With
``link_faults`` (the process swarm's model of ``drop`` and ``delay``), every proximity edge is
also left out with the drop share, drawn again every ``proximity_period_s`` from its own seeded
generator, and every proximity graph carries the delay in force, which each node applies to
what it receives (``node.ingress``); in process, the in-memory bus drops and holds single
deliveries itself instead.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from contracts.se2 import Pose2
from node.messages import (
    ClockTick,
    GroundTruth,
    KeyframeMsg,
    LoopClosureMeasurement,
    Message,
    ProximityGraph,
    RobotStates,
)
from simulator.faults import FaultCursor, FaultSchedule, FaultState
from simulator.frontend import FrontEnd, in_range_pairs
from simulator.scenario import Scenario, default_scenario
from simulator.world import World


def _every(period: float, dt: float) -> int:
    """Steps between periodic messages (0 when disabled)."""
    return 0 if period <= 0 else max(1, round(period / dt))


class Simulation:
    """A seeded run of ``scenario``; ``seed`` defaults to ``scenario.seed``.

    Attributes: ``t`` (s), ``steps``; ``true_initial_poses`` (tuple of ``n_robots`` world
    poses); ``keyframe_ground_truth`` (``robot -> keyframe -> world pose``);
    ``keyframe_odometry`` (``robot -> keyframe -> dead-reckoned pose in the robot's frame``);
    ``loop_closures`` (every measurement emitted so far); ``keyframe_log`` (``robot -> every
    KeyframeMsg published``, keyframe ``k`` at index ``k``: ``simulator.keyframe_log``).
    """

    def __init__(
        self,
        scenario: Scenario | None = None,
        seed: int | None = None,
        faults: FaultSchedule | None = None,
        link_faults: bool = False,
    ) -> None:
        self.scenario = sc = scenario if scenario is not None else default_scenario()
        self.seed = sc.seed if seed is None else seed
        root = np.random.SeedSequence(self.seed)
        control_ss, odometry_ss, lc_ss, placement_ss = root.spawn(4)
        n = sc.n_robots
        self.world = World(
            sc,
            [np.random.Generator(np.random.PCG64(s)) for s in control_ss.spawn(n)],
            np.random.Generator(np.random.PCG64(placement_ss)),
        )
        self.frontend = FrontEnd(
            sc,
            [np.random.Generator(np.random.PCG64(s)) for s in odometry_ss.spawn(n)],
            np.random.Generator(np.random.PCG64(lc_ss)),
        )
        self.steps = 0
        self._clock_every = _every(sc.clock_period_s, sc.dt)
        self._gt_every = _every(sc.ground_truth_period_s, sc.dt)
        self._states_every = _every(sc.robot_states_period_s, sc.dt)
        self._proximity_every = _every(sc.proximity_period_s, sc.dt)
        self._last_proximity: tuple[tuple[int, int], ...] | None = None
        self._last_proximity_step = 0
        self._started = False
        self.faults = faults.check(n) if faults is not None else FaultSchedule()
        self._fault_cursor = FaultCursor(self.faults)
        self._link_faults = link_faults
        self._last_delay_s = 0.0
        self._loss_rng = np.random.Generator(np.random.PCG64(root.spawn(1)[0]))
        self._lost: frozenset[tuple[int, int]] = frozenset()

    # -- views ---------------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Current simulated time (s)."""
        return self._time(self.steps)

    def _time(self, steps: int) -> float:
        return round(steps * self.scenario.dt, 9)

    @property
    def true_initial_poses(self) -> tuple[Pose2, ...]:
        """World pose of every robot at ``t = 0`` (its odometry frame's origin)."""
        return self.world.initial_poses

    @property
    def keyframe_ground_truth(self) -> dict[int, dict[int, Pose2]]:
        """``robot -> keyframe -> true world pose`` of every keyframe taken so far."""
        return {fe.robot: dict(enumerate(fe.true_poses)) for fe in self.frontend.robots}

    @property
    def keyframe_odometry(self) -> dict[int, dict[int, Pose2]]:
        """``robot -> keyframe -> dead-reckoned pose`` in the robot's own odometry frame."""
        return {fe.robot: dict(enumerate(fe.odom_poses)) for fe in self.frontend.robots}

    @property
    def keyframe_log(self) -> dict[int, list[KeyframeMsg]]:
        """``robot -> every KeyframeMsg published``, keyframe ``k`` at index ``k``."""
        return {fe.robot: fe.keyframes for fe in self.frontend.robots}

    @property
    def loop_closures(self) -> list[LoopClosureMeasurement]:
        """Every loop-closure measurement emitted so far, in order."""
        return list(self.frontend.loop_closures)

    # -- stepping ------------------------------------------------------------------------------

    def step(self) -> list[Message]:
        """Advance one ``dt``; return the messages generated, in stream order."""
        out: list[Message] = []
        if not self._started:
            self._started = True
            self._emit(out, first=True)
        self.world.step()
        self.steps += 1
        self._emit(out, first=False)
        return out

    def run(self, until_s: float | None = None) -> Iterator[Message]:
        """Yield every message until simulated time ``until_s`` (default ``duration_s``)."""
        end = self.scenario.duration_s if until_s is None else until_s
        last = round(end / self.scenario.dt - 1e-9)
        while self.steps < last:
            yield from self.step()

    def _emit(self, out: list[Message], first: bool) -> None:
        sc = self.scenario
        world, fe = self.world, self.frontend
        k = self.steps
        t = self._time(k)
        if self._clock_every and k % self._clock_every == 0:
            out.append(ClockTick(t, sc.clock_speed))
        for i in range(world.n):
            odometer, turned = world.odometer[i], world.turned[i]
            if first or fe.keyframe_due(i, odometer, turned):
                out.extend(fe.take_keyframe(i, t, world.pose(i), odometer, turned))
        if self._gt_every and k % self._gt_every == 0:
            out.extend(GroundTruth(t, i, world.pose(i), None) for i in range(world.n))
        pairs = self._faulted(in_range_pairs(world.x, world.y, sc.comm_range), t, k)
        edges = tuple(e for e in pairs if e not in self._lost) if self._lost else tuple(pairs)
        delay_s = self.fault_state.delay_s if self._link_faults else 0.0
        if (
            edges != self._last_proximity
            or delay_s != self._last_delay_s
            or k - self._last_proximity_step >= self._proximity_every
        ):
            out.append(ProximityGraph(t, edges, delay_s))
            self._last_proximity = edges
            self._last_delay_s = delay_s
            self._last_proximity_step = k
        if pairs:
            out.extend(fe.rendezvous(t, pairs))
        if self._states_every and k % self._states_every == 0:
            out.append(
                RobotStates(
                    t, tuple((i, world.x[i], world.y[i], world.theta[i]) for i in range(world.n))
                )
            )

    @property
    def fault_state(self) -> FaultState:
        """The faults in force at the last step."""
        return self._fault_cursor.state

    def _faulted(self, pairs: list[tuple[int, int]], t: float, k: int) -> list[tuple[int, int]]:
        """``pairs`` without the links the faults in force at ``t`` cut (updates the state)."""
        state = self._fault_cursor.catch_up(t)
        if state.groups:
            pairs = [(i, j) for i, j in pairs if state.linked(i, j)]
        if self._link_faults and self._proximity_every and k % self._proximity_every == 0:
            share = state.drop
            rng = self._loss_rng
            self._lost = frozenset(p for p in pairs if share > 0 and rng.random() < share)
        return pairs
