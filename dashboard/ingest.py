"""Ingest: one typed input (``dashboard.inputs``) folded into the swarm's state.

``SwarmState.apply(robot, topic, value, wall)`` takes what ``inputs.normalise`` returned. What is
kept::

    robot/<id>/status     latest status per node, and the latest *full* one (loop closures)
    robot/<id>/estimate   latest estimate per node
    robot/<id>/block      the last ``MAX_BLOCKS`` blocks per publishing robot (by hash, height),
                          and every distinct block per height (``ForkLog``: forks seen)
    robot/<id>/tx         the last ``MAX_GOSSIP_TXS`` gossiped transactions per robot
    robot/<id>/head       the node's latest announced head and chain id (what to sync)
    robot/<id>/sensor     scene observations: which keyframes saw which scene
    proximity             the latest ``ProximityGraph``
    groundtruth           current true positions (``RobotStates`` / ``GroundTruth``) and the
                          true pose of every keyframe (``GroundTruth`` with ``keyframe``)
    run                   the run metadata
    clock                 the swarm's simulated time

Bounds: state is kept only for the robots of the genesis when the dashboard has one
(``Trust``), else for at most ``MAX_ROBOTS`` robot ids (others: drop ``unknown_robot``); every
per-robot collection is bounded (``node_views``, ``MAX_GT_KEYFRAMES``, ``MAX_SCENES``). With a
genesis a status is used only when its head is a block the dashboard holds (so verified) or
the genesis (drop ``status:unbacked_head``), and a head announcement only on the genesis's
chain (drop ``head:wrong_chain``). Not thread-safe: the read model's lock guards it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from dashboard import chains
from dashboard.forks import ForkLog
from dashboard.inputs import BlockInput, Drop, HeadInput, Trust
from dashboard.node_views import NodeView, Pose, Position
from node.documents import Estimate, NodeStatus, RunInfo
from node.messages import GroundTruth, ProximityGraph, RobotStates, SceneObservation

MAX_ROBOTS = 256
"""Robot ids kept without a genesis to check them against."""
MAX_GT_KEYFRAMES = 100_000
"""Ground-truth keyframe poses kept per robot."""
MAX_SCENES = 1024
MAX_SCENE_OBSERVATIONS = 32
"""Keyframes kept per scene (the first ones that saw it)."""


@dataclass
class SwarmState:
    """Everything the read model knows, fed by ``apply``; see the module docstring."""

    trust: Trust | None = None
    nodes: dict[int, NodeView] = field(default_factory=dict)
    sim_t: float | None = None
    proximity: ProximityGraph | None = None
    positions: dict[int, Position] = field(default_factory=dict)
    gt_keyframes: dict[int, dict[int, Pose]] = field(default_factory=dict)
    run: RunInfo | None = None
    forks: ForkLog = field(default_factory=ForkLog)
    scenes: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    robot_ids: set[int] = field(default_factory=set)

    def admit(self, robot: int) -> None:
        """Raise ``Drop("unknown_robot")`` unless the dashboard keeps state for ``robot``."""
        if robot in self.robot_ids:
            return
        if self.trust is not None:
            if robot not in self.trust.robots:
                raise Drop("unknown_robot")
        elif len(self.robot_ids) >= MAX_ROBOTS:
            raise Drop("unknown_robot")
        self.robot_ids.add(robot)

    def view(self, robot: int) -> NodeView:
        """The node view of an admitted ``robot`` (created on first use)."""
        self.admit(robot)
        view = self.nodes.get(robot)
        if view is None:
            view = self.nodes[robot] = NodeView()
        return view

    def apply(self, robot: int | None, topic: str, value: Any, wall: float) -> None:
        """Fold one normalised input in (``Drop`` when it cannot be used)."""
        if robot is None:
            self._swarm_topic(topic, value)
            return
        view = self.view(robot)
        sim_t = self._robot_topic(view, topic, value)
        view.seen_at(sim_t if sim_t is not None else self.sim_t, wall)

    def _swarm_topic(self, topic: str, value: Any) -> None:
        if topic == "clock":
            if self.sim_t is None or value > self.sim_t:
                self.sim_t = value
        elif topic == "proximity":
            self.proximity = value
        elif isinstance(value, RobotStates):
            for robot, x, y, theta in value.poses:
                if robot in self.robot_ids or self._admits(robot):
                    self._set_position(robot, Position(value.t, x, y, theta))
        elif isinstance(value, GroundTruth):
            self.admit(value.robot)
            self._set_position(value.robot, Position(value.t, *value.pose))
            if value.keyframe is not None:
                kfs = self.gt_keyframes.setdefault(value.robot, {})
                if len(kfs) < MAX_GT_KEYFRAMES or value.keyframe in kfs:
                    kfs[value.keyframe] = value.pose
        elif isinstance(value, RunInfo):
            self.run = value

    def _admits(self, robot: int) -> bool:
        try:
            self.admit(robot)
        except Drop:
            return False
        return True

    def _robot_topic(self, view: NodeView, topic: str, value: Any) -> float | None:
        if isinstance(value, NodeStatus):
            if self.trust is not None and not chains.backs(
                self.nodes, self.trust.genesis_head, value.head.height, value.head.hash
            ):
                raise Drop("status:unbacked_head")
            view.set_status(value)
            return value.t
        if isinstance(value, Estimate):
            view.estimate = value
            return value.t
        if isinstance(value, BlockInput):
            view.add_block(value.block)
            self.forks.add(value.block.height, value.block.hash, value.block.signer)
        elif topic == "tx":
            view.add_gossip_tx(value)
        elif isinstance(value, HeadInput):
            if value.chain_id is not None:
                if self.trust is not None and value.chain_id != self.trust.genesis.genesis_hash:
                    raise Drop("head:wrong_chain")
                view.chain_id = value.chain_id
            view.latest_head = (value.height, value.hash)
        elif isinstance(value, SceneObservation):
            self._add_scene_observation(value)
        return None

    def _set_position(self, robot: int, pos: Position) -> None:
        old = self.positions.get(robot)
        if old is None or pos.t >= old.t:
            self.positions[robot] = pos

    def _add_scene_observation(self, obs: SceneObservation) -> None:
        seen = self.scenes.get(obs.scene)
        if seen is None:
            if len(self.scenes) >= MAX_SCENES:
                return
            seen = self.scenes[obs.scene] = []
        if len(seen) < MAX_SCENE_OBSERVATIONS and (obs.robot, obs.keyframe) not in seen:
            seen.append((obs.robot, obs.keyframe))
