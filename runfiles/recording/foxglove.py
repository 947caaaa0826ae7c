"""Channels derived for Foxglove's 3D panel: the map drawn from a recording's messages.

``FoxgloveDeriver.derive(key, record)`` returns, for one recorded message, the derived messages
to write beside it (``(topic, schema name, message)``), in Foxglove's well-known schemas with
JSON encoding::

    robot/<n>/estimate  ->  <p>/foxglove/robot/<n>/trajectory/<r>   foxglove.PosesInFrame
                            <p>/foxglove/robot/<n>/loop_closures     foxglove.SceneUpdate
    groundtruth         ->  <p>/foxglove/robots                      foxglove.SceneUpdate
    robot/<i>/sensor    ->  <p>/foxglove/scenes                      foxglove.SceneUpdate

``<p>`` is ``bftslam/<swarm>``. Node ``n``'s map (its trajectories, one per robot ``r``, and the
loop closures it used, drawn between their optimised keyframes) is in frame ``map_<n>``, anchored
at ``n``'s first keyframe; the robots' true poses (a sphere and a label each) and the scenes
(a cube at the true pose of the first keyframe that saw each) are in frame ``world``. Message
timestamps are the simulated time. ``SCHEMAS`` are the published definitions of those types,
limited to the fields written here (Foxglove recognises a schema by its name). Pure and bounded:
the deriver keeps the true pose of at most ``MAX_KEYFRAMES`` keyframes and ``MAX_SCENES``
scenes.
"""

from __future__ import annotations

import json
import math
from typing import Any

from node.documents import Estimate
from node.errors import DecodeError
from node.messages import GroundTruth, RobotStates, SceneObservation, decode_message

MAX_KEYFRAMES = 200_000
MAX_SCENES = 4096
PALETTE = (
    (0.12, 0.47, 0.71),
    (1.0, 0.5, 0.05),
    (0.17, 0.63, 0.17),
    (0.84, 0.15, 0.16),
    (0.58, 0.4, 0.74),
    (0.55, 0.34, 0.29),
    (0.89, 0.47, 0.76),
    (0.5, 0.5, 0.5),
    (0.74, 0.74, 0.13),
    (0.09, 0.75, 0.81),
)
"""One colour per robot id (modulo its length): matplotlib's tab10."""

Derived = tuple[str, str, dict[str, Any]]

# -- the schemas -----------------------------------------------------------------------------


def _object(title: str, **props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props}


_NUM = {"type": "number"}
_TIME = _object("time", sec={"type": "integer", "minimum": 0}, nsec={"type": "integer"})
_DURATION = _object("duration", sec={"type": "integer"}, nsec={"type": "integer"})
_VECTOR3 = _object("foxglove.Vector3", x=_NUM, y=_NUM, z=_NUM)
_POINT3 = _object("foxglove.Point3", x=_NUM, y=_NUM, z=_NUM)
_QUATERNION = _object("foxglove.Quaternion", x=_NUM, y=_NUM, z=_NUM, w=_NUM)
_POSE = _object("foxglove.Pose", position=_VECTOR3, orientation=_QUATERNION)
_COLOR = _object("foxglove.Color", r=_NUM, g=_NUM, b=_NUM, a=_NUM)
_LINE_TYPE = {
    "title": "foxglove.LineType",
    "oneOf": [
        {"title": "LINE_STRIP", "const": 0},
        {"title": "LINE_LOOP", "const": 1},
        {"title": "LINE_LIST", "const": 2},
    ],
}
_DELETION_TYPE = {
    "title": "foxglove.SceneEntityDeletionType",
    "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}],
}


def _array(item: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": item}


_SHAPE = {"pose": _POSE, "size": _VECTOR3, "color": _COLOR}
_ENTITY = _object(
    "foxglove.SceneEntity",
    timestamp=_TIME,
    frame_id={"type": "string"},
    id={"type": "string"},
    lifetime=_DURATION,
    frame_locked={"type": "boolean"},
    metadata=_array(
        _object("foxglove.KeyValuePair", key={"type": "string"}, value={"type": "string"})
    ),
    spheres=_array(_object("foxglove.SpherePrimitive", **_SHAPE)),
    cubes=_array(_object("foxglove.CubePrimitive", **_SHAPE)),
    lines=_array(
        _object(
            "foxglove.LinePrimitive",
            type=_LINE_TYPE,
            pose=_POSE,
            thickness=_NUM,
            scale_invariant={"type": "boolean"},
            points=_array(_POINT3),
            color=_COLOR,
            colors=_array(_COLOR),
            indices=_array({"type": "integer", "minimum": 0}),
        )
    ),
    texts=_array(
        _object(
            "foxglove.TextPrimitive",
            pose=_POSE,
            billboard={"type": "boolean"},
            font_size=_NUM,
            scale_invariant={"type": "boolean"},
            color=_COLOR,
            text={"type": "string"},
        )
    ),
)
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PosesInFrame": {
        **_object(
            "foxglove.PosesInFrame",
            timestamp=_TIME,
            frame_id={"type": "string"},
            poses=_array(_POSE),
        ),
        "description": "An array of timestamped poses for an object or reference frame in 3D space",
    },
    "foxglove.SceneUpdate": {
        **_object(
            "foxglove.SceneUpdate",
            deletions=_array(
                _object(
                    "foxglove.SceneEntityDeletion",
                    timestamp=_TIME,
                    type=_DELETION_TYPE,
                    id={"type": "string"},
                )
            ),
            entities=_array(_ENTITY),
        ),
        "description": "An update to the entities displayed in a 3D scene",
    },
}
"""Foxglove's ``PosesInFrame`` and ``SceneUpdate`` JSON schemas, with the fields written here."""


# -- the messages ----------------------------------------------------------------------------


def _time(t: float) -> dict[str, int]:
    ns = max(0, round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _pose(x: float, y: float, theta: float, z: float = 0.0) -> dict[str, Any]:
    return {
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2), "w": math.cos(theta / 2)},
    }


def _color(robot: int, alpha: float = 1.0) -> dict[str, float]:
    r, g, b = PALETTE[robot % len(PALETTE)]
    return {"r": r, "g": g, "b": b, "a": alpha}


class FoxgloveDeriver:
    """Derives the Foxglove channels of a recording, message by message (module docstring)."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        """``bftslam/<swarm>``."""
        self._truth: dict[tuple[int, int], tuple[float, float, float]] = {}
        self._scenes: set[str] = set()

    def derive(self, key: str, record: dict[str, Any]) -> list[Derived]:
        """The derived messages of ``record`` recorded on ``key`` (none for most). The record is
        read with its one parser (``node.documents``, ``node.messages``); one that does not
        parse derives nothing."""
        if not key.startswith(self.prefix + "/") or "undecodable" in record:
            return []
        rest = key[len(self.prefix) + 1 :].split("/")
        try:
            if len(rest) == 3 and rest[0] == "robot" and rest[2] == "estimate":
                return self._estimate(int(rest[1]), Estimate.from_json(record))
            if rest == ["groundtruth"] or (len(rest) == 3 and rest[2] == "sensor"):
                msg = decode_message(json.dumps(record).encode(), max_size=1 << 22)
            else:
                return []
        except (DecodeError, ValueError):
            return []
        if isinstance(msg, RobotStates):
            return [self._robots(msg)]
        if isinstance(msg, GroundTruth):
            self._ground_truth(msg)
        elif isinstance(msg, SceneObservation):
            return self._scene(msg)
        return []

    def _topic(self, *parts: object) -> str:
        return "/".join((self.prefix, "foxglove", *map(str, parts)))

    def _robots(self, states: RobotStates) -> Derived:
        entities = []
        for robot, x, y, theta in states.poses:
            entities.append(
                {
                    "timestamp": _time(states.t),
                    "frame_id": "world",
                    "id": f"robot {robot}",
                    "spheres": [
                        {
                            "pose": _pose(x, y, theta, 0.15),
                            "size": {"x": 0.3, "y": 0.3, "z": 0.3},
                            "color": _color(robot),
                        }
                    ],
                    "texts": [
                        {
                            "pose": _pose(x, y, 0.0, 0.5),
                            "billboard": True,
                            "font_size": 14.0,
                            "scale_invariant": True,
                            "color": _color(robot),
                            "text": str(robot),
                        }
                    ],
                }
            )
        return (self._topic("robots"), "foxglove.SceneUpdate", {"entities": entities})

    def _ground_truth(self, gt: GroundTruth) -> None:
        if gt.keyframe is not None and len(self._truth) < MAX_KEYFRAMES:
            self._truth[(gt.robot, gt.keyframe)] = gt.pose

    def _scene(self, obs: SceneObservation) -> list[Derived]:
        truth = self._truth.get((obs.robot, obs.keyframe))
        if obs.scene in self._scenes or truth is None or len(self._scenes) >= MAX_SCENES:
            return []
        self._scenes.add(obs.scene)
        entity = {
            "timestamp": _time(obs.t),
            "frame_id": "world",
            "id": f"scene {obs.scene}",
            "cubes": [
                {
                    "pose": _pose(*truth),
                    "size": {"x": 0.4, "y": 0.4, "z": 0.05},
                    "color": {"r": 0.2, "g": 0.2, "b": 0.2, "a": 0.6},
                }
            ],
            "metadata": [{"key": "scene", "value": obs.scene}],
        }
        return [(self._topic("scenes"), "foxglove.SceneUpdate", {"entities": [entity]})]

    def _estimate(self, node: int, estimate: Estimate) -> list[Derived]:
        frame = f"map_{node}"
        stamp = _time(estimate.t)
        out: list[Derived] = []
        ends: dict[tuple[int, int], tuple[float, float]] = {}
        for robot, rows in estimate.poses.items():
            poses = []
            for kf, x, y, theta in rows:
                ends[(robot, kf)] = (x, y)
                poses.append(_pose(x, y, theta))
            message = {"timestamp": stamp, "frame_id": frame, "poses": poses}
            out.append(
                (self._topic("robot", node, "trajectory", robot), "foxglove.PosesInFrame", message)
            )
        points = []
        for lc in estimate.loop_closures:
            a = ends.get((lc.sender, lc.sender_keyframe))
            b = ends.get((lc.receiver, lc.receiver_keyframe))
            if a is not None and b is not None:
                points += [{"x": a[0], "y": a[1], "z": 0.0}, {"x": b[0], "y": b[1], "z": 0.0}]
        line = {
            "type": 2,
            "pose": _pose(0.0, 0.0, 0.0),
            "thickness": 2.0,
            "scale_invariant": True,
            "points": points,
            "color": {"r": 0.85, "g": 0.1, "b": 0.1, "a": 0.9},
        }
        entity = {"timestamp": stamp, "frame_id": frame, "id": "loop closures", "lines": [line]}
        scene = {"entities": [entity]}
        out.append((self._topic("robot", node, "loop_closures"), "foxglove.SceneUpdate", scene))
        return out
