"""The Zenoh key space: every key of the protocol is built here and nowhere else.

Layout (``<swarm>`` is the genesis swarm id; robot ids are decimal)::

    bftslam/<swarm>/clock                    ClockTick (simulator)
    bftslam/<swarm>/proximity                ProximityGraph (simulator)
    bftslam/<swarm>/groundtruth              GroundTruth, RobotStates (simulator; recording only)
    bftslam/<swarm>/run                      run metadata (launcher), JSON
    bftslam/<swarm>/control                  control commands (launcher -> all), JSON
    bftslam/<swarm>/robot/<id>/sensor        KeyframeMsg, SceneObservation, LoopClosureMeasurement
    bftslam/<swarm>/robot/<id>/tx            signed transactions (gossip, binary)
    bftslam/<swarm>/robot/<id>/block         signed blocks (gossip, binary)
    bftslam/<swarm>/robot/<id>/head          head announcements (binary)
    bftslam/<swarm>/robot/<id>/posegraph     signed pose-graph chunks (binary)
    bftslam/<swarm>/robot/<id>/estimate      the node's optimised map (JSON)
    bftslam/<swarm>/robot/<id>/status        the node's chain and contract summary (JSON)
    bftslam/<swarm>/robot/<id>/chain         queryable: blocks after a block locator
    bftslam/<swarm>/robot/<id>/state         queryable: full status JSON

The robot id in a gossip key names the robot that *published* the message (the relayer), which
is what the proximity filter needs; the signer inside a message may be another robot.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

ROOT = "bftslam"
SWARM_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")

ROBOT_TOPICS = (
    "sensor",
    "tx",
    "block",
    "head",
    "posegraph",
    "estimate",
    "status",
    "chain",
    "state",
    "keyframes",
)
SWARM_TOPICS = ("clock", "proximity", "groundtruth", "run", "control")


@dataclass(frozen=True, slots=True)
class Keys:
    """Key builder for one swarm."""

    swarm: str

    def __post_init__(self) -> None:
        if not SWARM_PATTERN.match(self.swarm):
            raise ValueError(f"invalid swarm id {self.swarm!r}: use 1-64 of [A-Za-z0-9_-]")

    @property
    def prefix(self) -> str:
        """``bftslam/<swarm>``."""
        return f"{ROOT}/{self.swarm}"

    def swarm_topic(self, topic: str) -> str:
        """Key of a swarm-wide topic (``clock``, ``proximity``, ...)."""
        if topic not in SWARM_TOPICS:
            raise ValueError(f"unknown swarm topic {topic!r}")
        return f"{self.prefix}/{topic}"

    def robot(self, robot: int, topic: str) -> str:
        """Key of ``topic`` for ``robot``."""
        if topic not in ROBOT_TOPICS:
            raise ValueError(f"unknown robot topic {topic!r}")
        return f"{self.prefix}/robot/{robot}/{topic}"

    def all_robots(self, topic: str) -> str:
        """Key expression matching ``topic`` of every robot."""
        if topic not in ROBOT_TOPICS:
            raise ValueError(f"unknown robot topic {topic!r}")
        return f"{self.prefix}/robot/*/{topic}"

    @property
    def everything(self) -> str:
        """Key expression matching the whole key space of the swarm."""
        return f"{self.prefix}/**"

    def parse(self, key: str) -> tuple[int | None, str] | None:
        """Return ``(robot or None, topic)`` for a key of this swarm, ``None`` otherwise."""
        return _parse(self.prefix, key)


@lru_cache(maxsize=8192)
def _parse(swarm_prefix: str, key: str) -> tuple[int | None, str] | None:
    """``Keys.parse`` for ``swarm_prefix`` (cached: keys repeat endlessly)."""
    prefix = swarm_prefix + "/"
    if not key.startswith(prefix):
        return None
    parts = key[len(prefix) :].split("/")
    if len(parts) == 1 and parts[0] in SWARM_TOPICS:
        return (None, parts[0])
    if len(parts) == 3 and parts[0] == "robot" and parts[2] in ROBOT_TOPICS:
        if not parts[1].isdigit() or len(parts[1]) > 5:
            return None
        return (int(parts[1]), parts[2])
    return None
