"""Run a whole swarm in one process on the in-memory bus: same simulator, node, ledger,
contract and PGO code as the multi-process swarm, with no sockets and no wall clock.

Each simulator step's messages are published on the bus, then every delivery they cause (node
gossip, sync queries and replies) runs to completion before the next step. With the same seed
the run is bit-reproducible.

Faults (``RunConfig.faults``, ``simulator.faults``; ``_Faults`` drives a ``FaultCursor``) apply
at the first step at or after their time: ``kill`` closes the node's bus endpoint and its store
and drops its runtime (nothing it had not persisted survives, like SIGKILL); ``restart`` builds
a new ``NodeRuntime`` from the node's SQLite store and announces it; ``partition`` cuts links
across groups both in the simulator's proximity graph and on the bus; ``drop`` loses a seeded
share of node-to-node deliveries; ``delay`` holds them for ``delay_s`` simulated seconds. Heads
and validated loop closures are sampled after every step and the blocks published are
collected, for the ``faults`` report (``bftslam.evaluation.faults``, plus ``bus``: deliveries
the faults dropped and those still held at the end).
"""

from __future__ import annotations

import functools
import random
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from bftslam.evaluation.faults import FaultTimeline
from bftslam.run_config import RunConfig
from contracts import Status
from node import crypto
from node.block import Block
from node.errors import DecodeError
from node.genesis import Genesis
from node.keys import Keys
from node.mapping.pgo import optimise
from node.runtime import Action, Listen, NodeRuntime, Publish, Request
from node.sealed import Sealer
from node.store import BlockStore
from node.transport.base import Transport
from node.transport.memory import MemoryBus, MemoryTransport
from node.transport.neighbours import NeighbourSubscriptions
from simulator.faults import FaultCursor, FaultEvent, FaultSchedule
from simulator.keyframe_log import serve_keyframe_log
from simulator.publishing import sealed
from simulator.scenario import Scenario
from simulator.simulation import Simulation

Tap = Callable[[str, bytes, float], None]
"""``(key, payload, simulated time)`` of every publication on the bus."""


class Driver:
    """Drives one runtime on a transport, single-threaded: its subscriptions (``attach``), the
    per-neighbour ones of its ``Listen`` actions, its requests' replies, its queued actions."""

    def __init__(self, runtime: NodeRuntime, transport: Transport) -> None:
        self.runtime, self.transport = runtime, transport
        self.neighbours = NeighbourSubscriptions(
            transport, runtime.peer_subscriptions, self.on_sample
        )

    def on_sample(self, key: str, payload: bytes) -> None:
        self.runtime.handle(key, payload)
        self.flush()

    def on_query(self, query: Any) -> None:
        for reply in self.runtime.handle_query(query.key, query.payload):
            query.reply(reply)
        query.finish()
        self.flush()

    def _on_reply(self, tag: str, _key: str, payload: bytes) -> None:
        self.runtime.handle_reply(tag, payload)
        self.flush()

    def _on_done(self, tag: str) -> None:
        self.runtime.handle_reply_done(tag)
        self.flush()

    def flush(self) -> None:
        """Execute the runtime's queued actions on the transport."""
        actions: list[Action] = self.runtime.drain()
        transport = self.transport
        for action in actions:
            if isinstance(action, Publish):
                transport.publish(action.key, action.payload)
            elif isinstance(action, Request):
                transport.request(
                    action.key,
                    action.payload,
                    partial(self._on_reply, action.tag),
                    partial(self._on_done, action.tag),
                )
            elif isinstance(action, Listen):
                self.neighbours.update(action.peers)


def attach(runtime: NodeRuntime, transport: Transport) -> Driver:
    """Subscribe a runtime to its keys on a transport (single-threaded delivery); the
    ``Driver`` returned flushes what the runtime asks for and follows its neighbours."""
    driver = Driver(runtime, transport)
    for expr in runtime.subscriptions():
        transport.subscribe(expr, driver.on_sample)
    for key in runtime.queryables():
        transport.serve(key, driver.on_query)
    return driver


@dataclass
class InProcessResult:
    """Nodes at the end of the run (a restarted robot's latest runtime; a robot still ``down``
    keeps the runtime it had when killed), the simulation, timing, and the ``faults`` report
    (``None`` without faults)."""

    nodes: dict[int, NodeRuntime]
    simulation: Simulation
    genesis: Genesis
    wall_s: float
    duration_s: float
    faults: dict[str, Any] | None = None
    down: frozenset[int] = frozenset()
    faults_wall: dict[str, Any] | None = None
    """Wall seconds of each heal's reconvergence and restart's catch-up (``_Faults.wall``)."""

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second."""
        return self.duration_s / self.wall_s if self.wall_s > 0 else float("inf")


class _Swarm:
    """The nodes of one in-process run on a bus, with SQLite stores where asked; kill/restart."""

    def __init__(
        self,
        spec: RunConfig,
        genesis: Genesis,
        bus: MemoryBus,
        data_dir: Path | None,
        stored: frozenset[int] | None,
    ) -> None:
        self.spec, self.genesis, self.bus = spec, genesis, bus
        self.data_dir, self.stored = data_dir, stored
        self.nodes: dict[int, NodeRuntime] = {}
        self.endpoints: dict[int, MemoryTransport] = {}
        self.drivers: dict[int, Driver] = {}
        self.stores: dict[int, BlockStore] = {}
        self.down: set[int] = set()
        self.persisted: dict[int, set[bytes]] = {}
        for robot in genesis.authority_ids:
            self.start(robot)

    def start(self, robot: int) -> NodeRuntime:
        """A node for ``robot`` (from its store when it has one), attached to a new endpoint."""
        store = None
        if self.data_dir is not None and (self.stored is None or robot in self.stored):
            folder = self.data_dir / f"node{robot}"
            folder.mkdir(parents=True, exist_ok=True)
            store = self.stores[robot] = BlockStore(folder / "ledger.sqlite", self.genesis)
        config = self.spec.node_config(robot)
        runtime = NodeRuntime(
            config, self.genesis, crypto.dev_key(robot), store, optimiser=optimise
        )
        endpoint = self.bus.endpoint(robot)
        self.drivers[robot] = attach(runtime, endpoint)
        self.nodes[robot], self.endpoints[robot] = runtime, endpoint
        self.down.discard(robot)
        return runtime

    def kill(self, robot: int) -> int:
        """Stop ``robot`` at once, like SIGKILL; return how many blocks its store holds."""
        self.endpoints[robot].close()
        self.down.add(robot)
        store = self.stores.pop(robot, None)
        if store is None:
            self.persisted[robot] = set()
            return 0
        self.persisted[robot] = {s.block.hash for s in store.iter_blocks()}
        store.close()
        return len(self.persisted[robot])

    def restart(self, robot: int) -> int:
        """Start ``robot`` again from its store; return how many persisted blocks it lacks."""
        runtime = self.start(robot)
        runtime.announce()
        self.drivers[robot].flush()
        return sum(1 for h in self.persisted.get(robot, ()) if runtime.ledger.block(h) is None)

    def close(self) -> None:
        """Close every store."""
        for store in self.stores.values():
            store.close()
        self.stores.clear()


class _Faults:
    """Applies a schedule to a ``_Swarm`` and its bus, and samples what happens."""

    def __init__(
        self, schedule: FaultSchedule, swarm: _Swarm, keys: Keys, seed: int, honest: set[int]
    ) -> None:
        self.schedule, self.swarm, self.honest = schedule, swarm, honest
        self.cursor = FaultCursor(schedule)
        self._rng = random.Random(f"bftslam-faults-{seed}")
        self.timeline = FaultTimeline(lag_blocks=0)
        self._last_head: dict[int, bytes] = {}
        self._seen: set[bytes] = set()
        self._wall_applied: list[tuple[float, str, float]] = []
        self._wall_step: dict[float, float] = {}
        swarm.bus.link = self._link
        swarm.bus.endpoint().subscribe(keys.all_robots("block"), self._on_block)

    def _link(self, source: int, dest: int, key: str) -> float | None:
        state = self.cursor.state
        if state.groups and not state.linked(source, dest):
            return None
        if state.drop and self._rng.random() < state.drop:
            return None
        return state.delay_s

    def _on_block(self, _key: str, payload: bytes) -> None:
        if payload in self._seen:
            return
        self._seen.add(payload)
        g = self.swarm.genesis
        try:
            block = Block.decode(payload, max_txs=g.max_block_txs, max_tx_bytes=g.max_tx_bytes)
        except DecodeError:
            return
        self.timeline.block(
            block.hash.hex(),
            block.header.parent_hash.hex(),
            block.height,
            (tx.hex() for tx in block.tx_ids),
        )

    def apply_due(self, t: float) -> None:
        """Apply the events due by simulated time ``t``."""
        for event in self.cursor.advance(t):
            self._apply(event, t)

    def _apply(self, event: FaultEvent, t: float) -> None:
        done: dict[str, Any] = {**event.describe(), "t": t, "planned_t": event.t}
        if event.action == "kill":
            done["persisted_blocks"] = {str(r): self.swarm.kill(r) for r in event.robots}
        elif event.action == "restart":
            done["persisted_blocks"] = {
                str(r): len(self.swarm.persisted.get(r, ())) for r in event.robots
            }
            done["persisted_blocks_lost"] = {str(r): self.swarm.restart(r) for r in event.robots}
            for r in event.robots:
                self._last_head.pop(r, None)
        self.timeline.inject(done)
        self._wall_applied.append((t, event.action, time.perf_counter()))
        if event.action == "restart":
            self.observe(t)  # the head each restarted node loaded from its store

    def observe(self, t: float) -> None:
        """Sample every running node whose head changed."""
        self._wall_step[t] = time.perf_counter()
        for robot, node in self.swarm.nodes.items():
            if robot in self.swarm.down:
                continue
            head = node.ledger.head
            if self._last_head.get(robot) == head.hash:
                continue
            self._last_head[robot] = head.hash
            state = node.ledger.state
            reorgs = node.counters["reorgs"]
            self.timeline.head(
                t,
                robot,
                head.hash.hex(),
                head.height,
                state.state_root().hex(),
                reorgs,
                node.counters["reorg_depth_max"],
            )
            validated = (
                r.proposal.edge_key for r in state.contract.records if r.status is Status.VALIDATED
            )
            self.timeline.validated(t, robot, validated, reorgs)

    def report(self) -> dict[str, Any]:
        """The ``faults`` section (``bftslam.evaluation.faults``)."""
        return self.timeline.report(self.honest, self.schedule.describe())

    def wall(self, report: dict[str, Any]) -> dict[str, Any]:
        """Wall seconds from each heal / restart to the end of the step where the swarm agreed
        again / the node caught up (not in the report: it must not depend on the machine)."""

        def span(action: str, t: float, until: float | None) -> float | None:
            applied = [w for at, a, w in self._wall_applied if a == action and at == t]
            end = self._wall_step.get(until) if until is not None else None
            return None if not applied or end is None else end - applied[0]

        return {
            "heals": [span("heal", h["t"], h["converged_t"]) for h in report["heals"]],
            "restarts": [
                span("restart", r["restarted_t"], r["caught_up_t"]) for r in report["restarts"]
            ],
        }


Step = tuple[float, list[tuple[str, bytes]]]
"""The simulated time after one simulator step and the ``(key, payload)`` it publishes."""


def dev_sealer(genesis: Genesis) -> Sealer:
    """The simulator's sealer in process: the INSECURE dev simulator key of ``make_dev_genesis``
    for ``genesis``'s chain id."""
    return Sealer(crypto.dev_simulator_key(), genesis.genesis_hash)


def _stepped(sim: Simulation, keys: Keys, duration: float, sealer: Sealer) -> Iterator[Step]:
    """Step ``sim`` to ``duration``, sealing each step's messages (after the step, so a fault
    applied at that time is already in force when they are published)."""
    while sim.t < duration:
        messages = sim.step()
        yield sim.t, [sealed(keys, sealer, msg) for msg in messages]


@functools.lru_cache(maxsize=2)
def _simulation_stream(
    scenario: Scenario, seed: int, duration: float, swarm: str, sealer: Sealer
) -> tuple[Simulation, tuple[Step, ...]]:
    """The whole message stream of one simulation, and the simulation at its end (memoised:
    an experiment's runs of one seed and genesis differ only in their nodes)."""
    sim = Simulation(scenario, seed=seed)
    return sim, tuple(_stepped(sim, Keys(swarm), duration, sealer))


def run_in_process(
    spec: RunConfig,
    tap: Tap | None = None,
    progress: Callable[[float], None] | None = None,
    *,
    reuse_simulation: bool = False,
    data_dir: Path | None = None,
) -> InProcessResult:
    """Run ``spec`` to its duration; ``tap`` sees every publication (for recording).

    ``reuse_simulation``: replay a memoised stream of the simulator's messages for ``(scenario,
    seed, duration, swarm)`` instead of stepping a new ``Simulation`` (runs without faults
    only). The world never depends on the nodes, so the stream, and therefore the run, is
    bit-identical; an experiment's runs of one seed share one simulation of the world.

    ``data_dir``: every node keeps a SQLite ``BlockStore`` at ``data_dir/node<i>/ledger.sqlite``
    (a node resumes from a store already there); without it only the robots a fault kills keep
    one, in a temporary directory removed at the end."""
    start = time.perf_counter()
    genesis = spec.genesis()
    keys = Keys(genesis.swarm)
    bus = MemoryBus()
    schedule = spec.faults.check(spec.scenario.n_robots) if spec.faults else None
    with ExitStack() as stack:
        stored = None
        if data_dir is None and schedule is not None and schedule.killed():
            temp = stack.enter_context(tempfile.TemporaryDirectory(prefix="bftslam-faults-"))
            data_dir, stored = Path(temp), schedule.killed()
        swarm = _Swarm(spec, genesis, bus, data_dir, stored)
        stack.callback(swarm.close)
        honest = set(genesis.authority_ids) - set(spec.byzantine)
        faults = _Faults(schedule, swarm, keys, spec.seed, honest) if schedule else None
        duration = spec.duration
        clock = [0.0]
        publisher = bus.endpoint()
        if tap is not None:
            publisher.subscribe(keys.everything, lambda k, p: tap(k, p, clock[0]))
        steps: Iterable[Step]
        sealer = dev_sealer(genesis)
        if reuse_simulation and schedule is None:
            sim, steps = _simulation_stream(
                spec.scenario, spec.seed, duration, genesis.swarm, sealer
            )
        else:
            sim = Simulation(spec.scenario, seed=spec.seed, faults=schedule)
            steps = _stepped(sim, keys, duration, sealer)
        serve_keyframe_log(publisher, keys, sim, lambda: clock[0], sealer)
        next_progress = 0.0
        for t, batch in steps:
            clock[0] = t
            if faults is not None:
                faults.apply_due(t)
            bus.advance(t)
            for key, payload in batch:
                publisher.publish(key, payload)
            bus.deliver()
            if faults is not None:
                faults.observe(t)
            if progress is not None and t >= next_progress:
                progress(t)
                next_progress = t + 10.0
        nodes = swarm.nodes
        for robot in sorted(nodes):
            if robot not in swarm.down:
                nodes[robot].finish()
                swarm.drivers[robot].flush()
        bus.deliver()
        report = wall = None
        if faults is not None:
            faults.observe(sim.t)
            report = faults.report()
            report["bus"] = {"faulted_deliveries": bus.faulted, "held_at_end": bus.held()}
            wall = faults.wall(report)
        down = frozenset(swarm.down)
    wall_s = time.perf_counter() - start
    return InProcessResult(nodes, sim, genesis, wall_s, duration, report, down, wall)
