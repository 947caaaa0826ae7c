"""Where each simulator message goes in the key space, sealed with the simulator's key (shared
by the Zenoh service and the in-memory runner, so both publish exactly the same stream)."""

from __future__ import annotations

from node.keys import Keys
from node.messages import (
    ClockTick,
    GroundTruth,
    KeyframeMsg,
    LoopClosureMeasurement,
    Message,
    ProximityGraph,
    RobotStates,
    SceneObservation,
)
from node.sealed import Sealer


def key_for(keys: Keys, msg: Message) -> str:
    """The key a simulator message is published on.

    Keyframes and scene observations go to their robot's ``sensor``; a loop-closure measurement
    goes to the elected sender's ``sensor``; ground truth never reaches a node's sensor.
    """
    if isinstance(msg, ClockTick):
        return keys.swarm_topic("clock")
    if isinstance(msg, ProximityGraph):
        return keys.swarm_topic("proximity")
    if isinstance(msg, (GroundTruth, RobotStates)):
        return keys.swarm_topic("groundtruth")
    if isinstance(msg, (KeyframeMsg, SceneObservation)):
        return keys.robot(msg.robot, "sensor")
    if isinstance(msg, LoopClosureMeasurement):
        return keys.robot(msg.sender, "sensor")
    raise TypeError(f"no key for {type(msg).__name__}")


def sealed(keys: Keys, sealer: Sealer, msg: Message) -> tuple[str, bytes]:
    """``(key, payload)`` of ``msg``: its key (``key_for``) and its wire form sealed for that
    key (``node.sealed``)."""
    key = key_for(keys, msg)
    return key, sealer.seal(key, msg)
