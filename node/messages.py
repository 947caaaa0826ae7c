"""Sensor and world messages shared by the simulator, the nodes, the recorder and the dashboard.

Every message is an immutable value type with ``to_json() -> dict`` and a validating
``from_json(dict)`` that raises :class:`node.errors.DecodeError` with a one-line reason.
``encode_message`` / ``decode_message`` give the wire form: compact UTF-8 JSON with a ``"type"``
tag and ``"v": 1``, e.g.::

    {"type":"keyframe","v":1,"robot":3,"keyframe":12,"t":41.7,"pose":[...],...}

Conventions: times ``t`` are simulated seconds (finite, >= 0); a pose or transform is
``(x, y, theta)`` in metres and radians with ``theta`` in ``[-pi, pi]``; a covariance is a
row-major 3x3 matrix as 9 floats ordered ``(x, y, theta)``, symmetric with a non-negative
diagonal (positive for a loop closure). Floats survive a JSON round trip bit for bit
(Python's shortest ``repr``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from itertools import pairwise
from typing import Any, ClassVar

from contracts.proposal import (
    MAX_DESCRIPTOR_LENGTH,
    MAX_KEYFRAME_ID,
    MAX_ROBOT_ID,
    MAX_SCENE_LENGTH,
    LoopClosureProposal,
)
from contracts.se2 import Matrix3, Pose2
from node.errors import DecodeError

WIRE_VERSION = 1
DEFAULT_MAX_SIZE = 65536
MAX_EDGES = 4096
MAX_DELAY_S = 60.0
"""Longest ``delay`` fault a proximity graph may carry (simulated seconds): beyond a minute a
held peer message is no longer a delay but a partition, which the graph says with its edges."""
MAX_ROBOTS_IN_STATES = 1024
MAX_TIME_S = float(2**32)
"""Latest simulated time any message may carry (about 136 years): every time a node derives
from a message (block timestamps in u64 milliseconds, schedules) stays in range."""
SEAL_FIELDS = ("signer", "sig")
"""The fields ``node.sealed`` appends to a message signed by the simulator (readers that do not
act on a message, e.g. the recorder and the evaluation, strip them; nodes verify them)."""
CONTROL_COMMANDS = ("finish",)

RobotState = tuple[int, float, float, float]
"""``(robot, x, y, theta)``: a robot's ground-truth pose in the world frame."""


# -- field validators ------------------------------------------------------------------------


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _int(data: dict[str, Any], key: str, lo: int, hi: int) -> int:
    value = data[key]
    if not _is_int(value) or not lo <= value <= hi:
        raise DecodeError(f"{key} must be an integer in {lo}..{hi}")
    return int(value)


def _float_value(value: object, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DecodeError(f"{key} must be a number")
    try:
        out = float(value)
    except OverflowError:  # an integer beyond the float range
        raise DecodeError(f"{key} must be finite") from None
    if not math.isfinite(out):
        raise DecodeError(f"{key} must be finite")
    return out


def _time(data: dict[str, Any], key: str = "t") -> float:
    value = _float_value(data[key], key)
    if not 0 <= value <= MAX_TIME_S:
        raise DecodeError(f"{key} must be in [0, {MAX_TIME_S:g}] s")
    return value


def _floats(value: object, key: str, length: int) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise DecodeError(f"{key} must be a list of {length} numbers")
    return tuple(_float_value(v, key) for v in value)


def _pose(data: dict[str, Any], key: str) -> Pose2:
    x, y, theta = _floats(data[key], key, 3)
    if not -math.pi <= theta <= math.pi:
        raise DecodeError(f"{key} theta must be in [-pi, pi]")
    return (x, y, theta)


def _covariance(data: dict[str, Any], key: str, positive: bool = False) -> Matrix3:
    cov = _floats(data[key], key, 9)
    for r in range(3):
        if cov[4 * r] < 0 or (positive and cov[4 * r] == 0):
            kind = "positive" if positive else "non-negative"
            raise DecodeError(f"{key} must have a {kind} diagonal")
        for c in range(r + 1, 3):
            a, b = cov[3 * r + c], cov[3 * c + r]
            if abs(a - b) > 1e-9 * (1.0 + abs(a)):
                raise DecodeError(f"{key} must be symmetric")
    return cov  # type: ignore[return-value]


def _text(data: dict[str, Any], key: str, lo: int, hi: int) -> str:
    value = data[key]
    if not isinstance(value, str) or not lo <= len(value) <= hi:
        raise DecodeError(f"{key} must be a string of {lo}..{hi} characters")
    return value


def _fields(data: object, name: str, keys: tuple[str, ...]) -> dict[str, Any]:
    """Check that ``data`` is a dict with exactly ``keys``; return it."""
    if not isinstance(data, dict):
        raise DecodeError(f"{name} must be a JSON object")
    missing = [k for k in keys if k not in data]
    if missing:
        raise DecodeError(f"{name}: missing field(s) {', '.join(missing)}")
    unknown = sorted(repr(k)[:40] for k in data if k not in keys)
    if unknown:
        more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
        raise DecodeError(f"{name}: unknown field(s) {', '.join(unknown[:5])}{more}")
    return data


# -- message types ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ClockTick:
    """Simulated time ``t`` (s) and ``speed``, the ratio of simulated to wall time (> 0)."""

    TYPE: ClassVar[str] = "clock"
    t: float
    speed: float

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object of the fields."""
        return {"t": self.t, "speed": self.speed}

    @classmethod
    def from_json(cls, data: Any) -> ClockTick:
        """Parse and validate; raise ``DecodeError``."""
        d = _fields(data, cls.TYPE, ("t", "speed"))
        speed = _float_value(d["speed"], "speed")
        if speed <= 0:
            raise DecodeError("speed must be > 0")
        return cls(_time(d), speed)


@dataclass(frozen=True, slots=True)
class ProximityGraph:
    """Robots within radio range at time ``t``: ``edges`` are sorted unique pairs ``(i, j)``,
    ``i < j`` (JSON: ``[{"i": 0, "j": 3}, ...]``, which viewers' message paths reach).
    ``delay_s``: the ``delay`` fault in force in a process swarm (simulated seconds every node
    holds node-to-node messages for, ``node.ingress``); omitted from the JSON when 0.
    """

    TYPE: ClassVar[str] = "proximity"
    t: float
    edges: tuple[tuple[int, int], ...]
    delay_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object of the fields."""
        out: dict[str, Any] = {"t": self.t, "edges": [{"i": i, "j": j} for i, j in self.edges]}
        if self.delay_s:
            out["delay_s"] = self.delay_s
        return out

    @classmethod
    def from_json(cls, data: Any) -> ProximityGraph:
        """Parse and validate; raise ``DecodeError``."""
        delayed = isinstance(data, dict) and "delay_s" in data
        d = _fields(data, cls.TYPE, ("t", "edges", "delay_s") if delayed else ("t", "edges"))
        delay_s = _float_value(d["delay_s"], "delay_s") if delayed else 0.0
        if not 0 <= delay_s <= MAX_DELAY_S:
            raise DecodeError(f"delay_s must be in [0, {MAX_DELAY_S:g}]")
        raw = d["edges"]
        if not isinstance(raw, list) or len(raw) > MAX_EDGES:
            raise DecodeError(f"edges must be a list of at most {MAX_EDGES} pairs")
        edges: list[tuple[int, int]] = []
        for pair in raw:
            if (
                not isinstance(pair, dict)
                or set(pair) != {"i", "j"}
                or not all(_is_int(v) and 0 <= v <= MAX_ROBOT_ID for v in pair.values())
            ):
                raise DecodeError(f'edges must hold {{"i", "j"}} robot ids in 0..{MAX_ROBOT_ID}')
            i, j = int(pair["i"]), int(pair["j"])
            if i >= j:
                raise DecodeError("edges must hold pairs (i, j) with i < j")
            edges.append((i, j))
        if any(a >= b for a, b in pairwise(edges)):
            raise DecodeError("edges must be sorted and unique")
        return cls(_time(d), tuple(edges), delay_s)


@dataclass(frozen=True, slots=True)
class KeyframeMsg:
    """A keyframe of ``robot``'s odometry.

    ``pose``: dead-reckoned pose in the robot's own odometry frame (``(0, 0, 0)`` at keyframe
    0). ``odometry``: noisy relative motion from the previous keyframe (identity for keyframe
    0), so ``pose_k = pose_{k-1} * odometry_k``. ``covariance``: 3x3 row-major body-frame
    covariance of ``odometry`` (all zeros for keyframe 0).
    """

    TYPE: ClassVar[str] = "keyframe"
    robot: int
    keyframe: int
    t: float
    pose: Pose2
    odometry: Pose2
    covariance: Matrix3

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object of the fields."""
        return {
            "robot": self.robot,
            "keyframe": self.keyframe,
            "t": self.t,
            "pose": list(self.pose),
            "odometry": list(self.odometry),
            "covariance": list(self.covariance),
        }

    @classmethod
    def from_json(cls, data: Any) -> KeyframeMsg:
        """Parse and validate; raise ``DecodeError``."""
        d = _fields(data, cls.TYPE, ("robot", "keyframe", "t", "pose", "odometry", "covariance"))
        return cls(
            _int(d, "robot", 0, MAX_ROBOT_ID),
            _int(d, "keyframe", 0, MAX_KEYFRAME_ID),
            _time(d),
            _pose(d, "pose"),
            _pose(d, "odometry"),
            _covariance(d, "covariance"),
        )


@dataclass(frozen=True, slots=True)
class SceneObservation:
    """Place recognition: ``robot``'s ``keyframe`` sees ``scene`` with ``descriptor``."""

    TYPE: ClassVar[str] = "scene"
    robot: int
    keyframe: int
    t: float
    scene: str
    descriptor: str

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object of the fields."""
        return {
            "robot": self.robot,
            "keyframe": self.keyframe,
            "t": self.t,
            "scene": self.scene,
            "descriptor": self.descriptor,
        }

    @classmethod
    def from_json(cls, data: Any) -> SceneObservation:
        """Parse and validate; raise ``DecodeError``."""
        d = _fields(data, cls.TYPE, ("robot", "keyframe", "t", "scene", "descriptor"))
        return cls(
            _int(d, "robot", 0, MAX_ROBOT_ID),
            _int(d, "keyframe", 0, MAX_KEYFRAME_ID),
            _time(d),
            _text(d, "scene", 1, MAX_SCENE_LENGTH),
            _text(d, "descriptor", 0, MAX_DESCRIPTOR_LENGTH),
        )


_LC_FIELDS = (
    "t",
    "scene",
    "sender",
    "sender_keyframe",
    "receiver",
    "receiver_keyframe",
    "transform",
    "covariance",
    "sender_pose",
    "receiver_pose",
    "descriptor",
)


@dataclass(frozen=True, slots=True)
class LoopClosureMeasurement:
    """An inter-robot loop closure measured by ``sender`` at a rendezvous.

    ``transform`` = ``inv(P_sender) * P_receiver`` of the two keyframes' poses (measured, i.e.
    true relative pose times body-frame noise), ``covariance`` its 3x3 body-frame covariance.
    ``sender_pose`` / ``receiver_pose`` are the keyframe poses in each robot's own odometry
    frame (as in their ``KeyframeMsg``). Unlike a keyframe's, the covariance must have a
    positive diagonal (the contract requires it).
    """

    TYPE: ClassVar[str] = "loop_closure"
    t: float
    scene: str
    sender: int
    sender_keyframe: int
    receiver: int
    receiver_keyframe: int
    transform: Pose2
    covariance: Matrix3
    sender_pose: Pose2
    receiver_pose: Pose2
    descriptor: str

    def to_proposal(self) -> LoopClosureProposal:
        """Return the contract proposal carrying this measurement."""
        return LoopClosureProposal(
            scene=self.scene,
            sender=self.sender,
            sender_keyframe=self.sender_keyframe,
            receiver=self.receiver,
            receiver_keyframe=self.receiver_keyframe,
            transform=self.transform,
            covariance=self.covariance,
            sender_pose=self.sender_pose,
            receiver_pose=self.receiver_pose,
            descriptor=self.descriptor,
        )

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object of the fields."""
        return {
            "t": self.t,
            "scene": self.scene,
            "sender": self.sender,
            "sender_keyframe": self.sender_keyframe,
            "receiver": self.receiver,
            "receiver_keyframe": self.receiver_keyframe,
            "transform": list(self.transform),
            "covariance": list(self.covariance),
            "sender_pose": list(self.sender_pose),
            "receiver_pose": list(self.receiver_pose),
            "descriptor": self.descriptor,
        }

    @classmethod
    def from_json(cls, data: Any) -> LoopClosureMeasurement:
        """Parse and validate; raise ``DecodeError``."""
        d = _fields(data, cls.TYPE, _LC_FIELDS)
        sender = _int(d, "sender", 0, MAX_ROBOT_ID)
        receiver = _int(d, "receiver", 0, MAX_ROBOT_ID)
        if sender == receiver:
            raise DecodeError("sender and receiver must differ")
        return cls(
            _time(d),
            _text(d, "scene", 1, MAX_SCENE_LENGTH),
            sender,
            _int(d, "sender_keyframe", 0, MAX_KEYFRAME_ID),
            receiver,
            _int(d, "receiver_keyframe", 0, MAX_KEYFRAME_ID),
            _pose(d, "transform"),
            _covariance(d, "covariance", positive=True),
            _pose(d, "sender_pose"),
            _pose(d, "receiver_pose"),
            _text(d, "descriptor", 0, MAX_DESCRIPTOR_LENGTH),
        )


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """True world pose of ``robot`` at ``t``; ``keyframe`` is set when ``t`` is a keyframe's
    (and left out of the JSON otherwise).

    For recording and evaluation only: nodes never read it.
    """

    TYPE: ClassVar[str] = "ground_truth"
    t: float
    robot: int
    pose: Pose2
    keyframe: int | None

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object of the fields."""
        out: dict[str, Any] = {"t": self.t, "robot": self.robot, "pose": list(self.pose)}
        if self.keyframe is not None:
            out["keyframe"] = self.keyframe
        return out

    @classmethod
    def from_json(cls, data: Any) -> GroundTruth:
        """Parse and validate; raise ``DecodeError``."""
        at_keyframe = isinstance(data, dict) and "keyframe" in data
        names = ("t", "robot", "pose", "keyframe") if at_keyframe else ("t", "robot", "pose")
        d = _fields(data, cls.TYPE, names)
        keyframe = _int(d, "keyframe", 0, MAX_KEYFRAME_ID) if at_keyframe else None
        return cls(_time(d), _int(d, "robot", 0, MAX_ROBOT_ID), _pose(d, "pose"), keyframe)


@dataclass(frozen=True, slots=True)
class RobotStates:
    """Ground-truth poses of all robots at ``t`` for the dashboard's live view.

    ``poses``: tuple of ``(robot, x, y, theta)`` sorted by unique robot id (JSON:
    ``[{"robot", "x", "y", "theta"}, ...]``).
    """

    TYPE: ClassVar[str] = "robot_states"
    t: float
    poses: tuple[RobotState, ...]

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object of the fields."""
        return {
            "t": self.t,
            "poses": [{"robot": r, "x": x, "y": y, "theta": th} for r, x, y, th in self.poses],
        }

    @classmethod
    def from_json(cls, data: Any) -> RobotStates:
        """Parse and validate; raise ``DecodeError``."""
        d = _fields(data, cls.TYPE, ("t", "poses"))
        raw = d["poses"]
        if not isinstance(raw, list) or len(raw) > MAX_ROBOTS_IN_STATES:
            raise DecodeError(f"poses must be a list of at most {MAX_ROBOTS_IN_STATES} entries")
        poses: list[RobotState] = []
        for entry in raw:
            if not isinstance(entry, dict) or set(entry) != {"robot", "x", "y", "theta"}:
                raise DecodeError('poses must hold {"robot", "x", "y", "theta"} entries')
            robot = _int(entry, "robot", 0, MAX_ROBOT_ID)
            x, y, theta = _pose({"pose": [entry["x"], entry["y"], entry["theta"]]}, "pose")
            poses.append((robot, x, y, theta))
        if any(a[0] >= b[0] for a, b in pairwise(poses)):
            raise DecodeError("poses must be sorted by unique robot id")
        return cls(_time(d), tuple(poses))


@dataclass(frozen=True, slots=True)
class ControlCommand:
    """A command to every node of the swarm from the simulator's key (the launcher holds it):
    ``finish`` ends the run at simulated time ``t`` after ``wall_s`` wall seconds."""

    TYPE: ClassVar[str] = "control"
    command: str
    t: float
    wall_s: float

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object of the fields."""
        return {"command": self.command, "t": self.t, "wall_s": self.wall_s}

    @classmethod
    def from_json(cls, data: Any) -> ControlCommand:
        """Parse and validate; raise ``DecodeError``."""
        d = _fields(data, cls.TYPE, ("command", "t", "wall_s"))
        command = d["command"]
        if command not in CONTROL_COMMANDS:
            raise DecodeError(f"command must be one of {', '.join(CONTROL_COMMANDS)}")
        return cls(command, _time(d), _time(d, "wall_s"))


Message = (
    ClockTick
    | ProximityGraph
    | KeyframeMsg
    | SceneObservation
    | LoopClosureMeasurement
    | GroundTruth
    | RobotStates
    | ControlCommand
)

MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.TYPE: cls
    for cls in (
        ClockTick,
        ProximityGraph,
        KeyframeMsg,
        SceneObservation,
        LoopClosureMeasurement,
        GroundTruth,
        RobotStates,
        ControlCommand,
    )
}


MAX_KEYFRAME_REQUEST_BYTES = 64


def encode_keyframe_request(first: int) -> bytes:
    """A node's request to its sensor's log for its keyframes from ``first`` on
    (``simulator.keyframe_log``)."""
    return json.dumps({"from": first}, separators=(",", ":")).encode()


def decode_keyframe_request(payload: bytes) -> int:
    """The first keyframe asked for; ``DecodeError`` with a one-line reason."""
    if len(payload) > MAX_KEYFRAME_REQUEST_BYTES:
        raise DecodeError("keyframe request: oversized")
    try:
        data = json.loads(payload)
    except (ValueError, RecursionError):
        raise DecodeError("keyframe request: invalid JSON") from None
    if not isinstance(data, dict) or set(data) != {"from"}:
        raise DecodeError('keyframe request: must be {"from": K}')
    first = data["from"]
    if isinstance(first, bool) or not isinstance(first, int) or not 0 <= first < 2**32:
        raise DecodeError("keyframe request: from must be an integer in 0..2**32-1")
    return first


def encode_message(msg: Message) -> bytes:
    """Return the wire form: compact UTF-8 JSON ``{"type": ..., "v": 1, **fields}``."""
    body: dict[str, Any] = {"type": msg.TYPE, "v": WIRE_VERSION}
    body.update(msg.to_json())
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()


def _reject_constant(name: str) -> Any:
    raise DecodeError(f"non-finite number {name}")


def decode_message(data: bytes, max_size: int = DEFAULT_MAX_SIZE) -> Message:
    """Parse and validate a wire message; raise ``DecodeError`` with a one-line reason.

    The seal of a message signed by the simulator (``SEAL_FIELDS``) is ignored here: nodes
    never act on this, they call ``node.sealed.open_sealed``, which verifies it."""
    if not isinstance(data, (bytes, bytearray)):
        raise DecodeError("a message must be bytes")
    if len(data) > max_size:
        raise DecodeError(f"message of {len(data)} bytes exceeds the limit of {max_size}")
    try:
        obj = json.loads(data.decode("utf-8"), parse_constant=_reject_constant)
    except (ValueError, RecursionError) as exc:
        # ValueError: invalid UTF-8, JSONDecodeError, integers beyond Python's str-conversion
        # limit; RecursionError: nesting deeper than the interpreter's stack.
        raise DecodeError(f"bad JSON: {type(exc).__name__}") from None
    if not isinstance(obj, dict):
        raise DecodeError("a message must be a JSON object")
    kind = obj.pop("type", None)
    version = obj.pop("v", None)
    for name in SEAL_FIELDS:  # a sealed message's signature: node.sealed verifies it
        obj.pop(name, None)
    if not isinstance(kind, str) or kind not in MESSAGE_TYPES:
        raise DecodeError(f"unknown message type {kind!r:.40}")
    if not _is_int(version) or version != WIRE_VERSION:
        raise DecodeError(f"unsupported version {version!r:.20} (expected {WIRE_VERSION})")
    return MESSAGE_TYPES[kind].from_json(obj)
