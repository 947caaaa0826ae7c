"""A small swarm of real ``NodeRuntime`` s on the in-memory bus, driven by hand.

The test sets the scene: which keyframe of which robot sits where (``World``), which robot
measures which loop closure and when. Every node is in range of every other (a complete
proximity graph), the clock advances in ticks of 0.5 s, blocks follow the genesis rules, and
every node executes the contract itself. Loop-closure measurements carry the true relative pose
(optionally with seeded noise) and each keyframe's pose in its robot's own odometry frame
(robot ``r``'s odometry frame starts at a different world pose for every robot).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from bftslam.inprocess import attach
from contracts import ContractParams, LoopClosureRecord, Status
from contracts.se2 import Pose2, se2_between, se2_compose, se2_inverse
from node import crypto
from node.attacks import parse_attack
from node.genesis import Genesis, make_dev_genesis
from node.keys import Keys
from node.mapping.pgo import optimise
from node.messages import ClockTick, LoopClosureMeasurement, ProximityGraph
from node.runtime import NodeConfig, NodeRuntime
from node.transport.memory import MemoryBus
from tests.sealing import seal

SWARM = "atk"
COV = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 0.0001)
TICK_S = 0.5

Vertex = tuple[int, int]


@dataclass
class World:
    """True world poses of keyframes; ``origin(r)`` is robot ``r``'s odometry frame."""

    poses: dict[Vertex, Pose2] = field(default_factory=dict)

    @staticmethod
    def origin(robot: int) -> Pose2:
        angle = 0.7 * robot
        return (3.0 * math.cos(angle), 3.0 * math.sin(angle), 0.4 * robot - 1.0)

    def place(self, robot: int, keyframe: int, pose: Pose2) -> Vertex:
        self.poses[(robot, keyframe)] = pose
        return (robot, keyframe)

    def around(self, centre: tuple[float, float], robots: Iterable[int], keyframe: int) -> None:
        """Put keyframe ``keyframe`` of each robot on a 1.5 m circle around ``centre``."""
        robots = list(robots)
        for i, robot in enumerate(robots):
            a = 2 * math.pi * i / len(robots)
            x, y = centre[0] + 1.5 * math.cos(a), centre[1] + 1.5 * math.sin(a)
            self.place(robot, keyframe, (x, y, math.remainder(a + 1.0, 2 * math.pi)))

    def odometry_pose(self, vertex: Vertex) -> Pose2:
        """The keyframe's pose in its robot's own odometry frame."""
        return se2_compose(se2_inverse(self.origin(vertex[0])), self.poses[vertex])


class Swarm:
    """``n`` nodes; ``attacks`` maps robot ids to ``--attack`` specs (the group of a
    ``collude`` spec without one is every attacked robot)."""

    def __init__(
        self,
        n: int,
        attacks: dict[int, str] | None = None,
        *,
        threshold: int = 1,
        seed: int = 1,
        noise: tuple[float, float] = (0.0, 0.0),
        **genesis_overrides: object,
    ) -> None:
        self.attacks = dict(attacks or {})
        params = ContractParams(security_threshold=threshold)
        self.genesis: Genesis = make_dev_genesis(
            n,
            swarm=SWARM,
            contract_params=genesis_overrides.pop("contract_params", params),  # type: ignore[arg-type]
            **genesis_overrides,  # type: ignore[arg-type]
        )
        self.keys = Keys(SWARM)
        self.bus = MemoryBus()
        self.nodes: dict[int, NodeRuntime] = {}
        byzantine = sorted(self.attacks)
        for robot in range(n):
            spec = self.attacks.get(robot)
            config = NodeConfig(
                robot=robot,
                attack=parse_attack(spec, group=byzantine) if spec else None,
                seed=seed,
                pgo_interval_s=1e9,
                status_interval_s=1e9,
                full_status_interval_s=1e9,
                posegraph_interval_s=1e9,
            )
            node = NodeRuntime(config, self.genesis, crypto.dev_key(robot), optimiser=optimise)
            attach(node, self.bus.endpoint())
            self.nodes[robot] = node
        self.publisher = self.bus.endpoint()
        self.t = 0.0
        self.world = World()
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        edges = tuple((i, j) for i in range(n) for j in range(i + 1, n))
        self.publish(self.keys.swarm_topic("proximity"), ProximityGraph(0.0, edges))
        for node in self.nodes.values():
            node.announce()
        self.tick()

    # -- driving ---------------------------------------------------------------------------------

    def publish(self, key: str, msg: ClockTick | ProximityGraph | LoopClosureMeasurement) -> None:
        self.publisher.publish(key, seal(self.genesis, key, msg))
        self.bus.deliver()

    def tick(self) -> None:
        self.publish(self.keys.swarm_topic("clock"), ClockTick(self.t, 1.0))

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of simulated time pass, tick by tick."""
        end = self.t + seconds
        while self.t + TICK_S <= end + 1e-9:
            self.t += TICK_S
            self.tick()

    def measure(self, scene: str, tail: Vertex, head: Vertex, descriptor: str = "") -> None:
        """Robot ``tail[0]`` measures the loop closure ``tail -> head`` at ``scene``, now."""
        transform = se2_between(self.world.poses[tail], self.world.poses[head])
        sx, sr = self.noise
        if sx > 0 or sr > 0:
            ex, ey = self.rng.normal(0.0, sx, 2)
            et = self.rng.normal(0.0, sr)
            transform = se2_compose(transform, (float(ex), float(ey), float(et)))
        msg = LoopClosureMeasurement(
            self.t,
            scene,
            tail[0],
            tail[1],
            head[0],
            head[1],
            transform,
            COV,
            self.world.odometry_pose(tail),
            self.world.odometry_pose(head),
            descriptor or f"desc-{scene}",
        )
        self.publish(self.keys.robot(tail[0], "sensor"), msg)

    # -- reading ---------------------------------------------------------------------------------

    @property
    def honest(self) -> dict[int, NodeRuntime]:
        return {r: n for r, n in self.nodes.items() if r not in self.attacks}

    def observer(self) -> NodeRuntime:
        """The lowest honest node."""
        return self.honest[min(self.honest)]

    def records(self, sender: int | None = None) -> list[LoopClosureRecord]:
        """The observer's contract records (of ``sender``)."""
        contract = self.observer().ledger.state.contract
        return [r for r in contract.records if sender is None or r.proposal.sender == sender]

    def record(self, tail: Vertex, head: Vertex) -> LoopClosureRecord:
        """The observer's record of the edge ``tail -> head`` (whatever its scene)."""
        (found,) = [r for r in self.records() if (r.proposal.tail, r.proposal.head) == (tail, head)]
        return found

    def validated(self, sender: int | None = None) -> list[LoopClosureRecord]:
        return [r for r in self.records(sender) if r.status is Status.VALIDATED]

    def honest_heads(self) -> set[tuple[bytes, bytes]]:
        return {(n.ledger.head.hash, n.ledger.state.state_root()) for n in self.honest.values()}

    def drops(self, robot: int, reason: str) -> int:
        """Messages robot ``robot`` dropped for ``reason``."""
        return self.nodes[robot].counters[f"dropped:{reason}"]


def canonical_signers(node: NodeRuntime) -> set[int]:
    """Signers of the blocks on ``node``'s canonical chain."""
    ledger = node.ledger
    blocks = (ledger.canonical_block(h) for h in range(1, ledger.head.height + 1))
    return {b.header.signer for b in blocks if b is not None}
