"""Run a whole swarm in one process on the in-memory bus: same simulator, node, ledger,
contract and PGO code as the multi-process swarm, with no sockets and no wall clock.

Each simulator step's messages are published on the bus, then every delivery they cause (node
gossip, sync queries and replies) runs to completion before the next step. With the same seed
the run is bit-reproducible.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

from contracts import ContractParams
from node import crypto
from node.attacks import parse_attack
from node.genesis import Genesis, make_dev_genesis
from node.keys import Keys
from node.messages import encode_message
from node.runtime import Action, Mode, NodeConfig, NodeRuntime, Publish, Request
from node.transport.base import Transport
from node.transport.memory import MemoryBus
from simulator.publishing import key_for
from simulator.scenario import Scenario
from simulator.simulation import Simulation

Tap = Callable[[str, bytes, float], None]
"""``(key, payload, simulated time)`` of every publication on the bus."""


@dataclass(frozen=True)
class SwarmSpec:
    """What to run: the scenario plus the node flags of the whole swarm."""

    scenario: Scenario
    byzantine: tuple[int, ...] = ()
    attack: str | None = None
    mode: Mode = "secured"
    seed: int = 1
    duration_s: float | None = None
    swarm: str = "sim"
    signer_limit: int | None = None
    proximity_filter: bool = True
    node_overrides: dict[str, Any] = field(default_factory=dict)
    contract: ContractParams | None = None
    """Contract parameters of the genesis (default: ``ContractParams()``)."""

    def genesis(self) -> Genesis:
        """Dev genesis for ``scenario.n_robots`` robots (deterministic dev keys)."""
        extra: dict[str, Any] = {}
        if self.signer_limit is not None:
            extra["signer_limit"] = self.signer_limit
        if self.contract is not None:
            extra["contract_params"] = self.contract
        return make_dev_genesis(self.scenario.n_robots, swarm=self.swarm, **extra)

    def node_config(self, robot: int) -> NodeConfig:
        """Flags of node ``robot``."""
        attack = parse_attack(self.attack) if robot in self.byzantine else None
        return NodeConfig(
            robot=robot,
            mode=self.mode,
            attack=attack,
            seed=self.seed,
            proximity_filter=self.proximity_filter,
            **self.node_overrides,
        )


def flush(runtime: NodeRuntime, transport: Transport) -> None:
    """Execute a runtime's queued actions on ``transport``."""
    actions: list[Action] = runtime.drain()
    for action in actions:
        if isinstance(action, Publish):
            transport.publish(action.key, action.payload)
        elif isinstance(action, Request):
            transport.request(
                action.key,
                action.payload,
                partial(_on_reply, runtime, transport, action.tag),
                partial(_on_done, runtime, transport, action.tag),
            )


def _on_reply(
    runtime: NodeRuntime, transport: Transport, tag: str, _key: str, payload: bytes
) -> None:
    runtime.handle_reply(tag, payload)
    flush(runtime, transport)


def _on_done(runtime: NodeRuntime, transport: Transport, tag: str) -> None:
    runtime.handle_reply_done(tag)
    flush(runtime, transport)


def attach(runtime: NodeRuntime, transport: Transport) -> None:
    """Subscribe a runtime to its keys on a transport (single-threaded delivery)."""

    def on_sample(key: str, payload: bytes) -> None:
        runtime.handle(key, payload)
        flush(runtime, transport)

    for expr in runtime.subscriptions():
        transport.subscribe(expr, on_sample)

    def on_query(query: Any) -> None:
        for reply in runtime.handle_query(query.key, query.payload):
            query.reply(reply)
        query.finish()
        flush(runtime, transport)

    for key in runtime.queryables():
        transport.serve(key, on_query)


@dataclass
class InProcessResult:
    """Nodes at the end of the run, the simulation, and timing."""

    nodes: dict[int, NodeRuntime]
    simulation: Simulation
    genesis: Genesis
    wall_s: float
    duration_s: float

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second."""
        return self.duration_s / self.wall_s if self.wall_s > 0 else float("inf")


def run_in_process(
    spec: SwarmSpec,
    tap: Tap | None = None,
    progress: Callable[[float], None] | None = None,
) -> InProcessResult:
    """Run ``spec`` to its duration; ``tap`` sees every publication (for recording)."""
    start = time.perf_counter()
    genesis = spec.genesis()
    keys = Keys(genesis.swarm)
    bus = MemoryBus()
    nodes: dict[int, NodeRuntime] = {}
    for robot in genesis.authority_ids:
        runtime = NodeRuntime(spec.node_config(robot), genesis, crypto.dev_key(robot))
        nodes[robot] = runtime
        attach(runtime, bus.endpoint())
    sim = Simulation(spec.scenario, seed=spec.seed)
    publisher = bus.endpoint()
    if tap is not None:
        publisher.subscribe(keys.everything, lambda k, p: tap(k, p, sim.t))
    duration = spec.duration_s if spec.duration_s is not None else spec.scenario.duration_s
    next_progress = 0.0
    while sim.t < duration:
        for msg in sim.step():
            publisher.publish(key_for(keys, msg), encode_message(msg))
        bus.deliver()
        if progress is not None and sim.t >= next_progress:
            progress(sim.t)
            next_progress = sim.t + 10.0
    for robot in sorted(nodes):
        nodes[robot].finish()
        flush(nodes[robot], publisher)
    bus.deliver()
    return InProcessResult(nodes, sim, genesis, time.perf_counter() - start, duration)
