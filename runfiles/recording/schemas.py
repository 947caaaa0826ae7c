"""The JSON Schemas of a recording's channels: one per topic kind (the last chunk of the key).

Every schema keeps to what Foxglove's JSON-schema parser reads (``FOXGLOVE_RULES``, checked by
``foxglove_problems``): the root is ``"type": "object"`` with ``properties``, every property has
one ``type`` (or is a ``oneOf`` of numeric constants), nested objects likewise, and no array
holds arrays. A topic carrying several message kinds (``sensor``: ``keyframe``, ``scene``,
``loop_closure``) lists the union of their properties, typed, for the viewer, and a ``oneOf``
with one exact sub-schema per kind, plus the ``undecodable`` record, for validators. The
documents' schemas are generated from their typed definitions (``node.documents``), the sensor
and world messages' from the ``node.messages`` dataclasses, the binary topics' views
(``node.wire.payload_to_json``) are written out below.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

from node import messages
from node.documents import Estimate, NodeStatus, RunInfo
from node.jsondoc import schema_of

JSON_TOPICS = (
    "clock",
    "proximity",
    "groundtruth",
    "run",
    "control",
    "sensor",
    "estimate",
    "status",
)
"""Topics whose payloads are JSON objects, recorded as they are."""
BINARY_TOPICS = ("tx", "block", "head", "posegraph")
"""Topics whose payloads are canonical binary, recorded as ``node.wire.payload_to_json``."""
PROFILE = "bftslam"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"

FOXGLOVE_RULES = (
    "every object schema has type object and a properties object",
    "every property has one type: boolean, string, number, integer, object or array",
    "a property without a type is a oneOf of numeric constants",
    "array items are objects or scalars, never arrays",
    "a string's contentEncoding is base64 or absent",
)
"""What Foxglove's JSON-schema parser (``parseJsonSchema`` of its mcap-support package)
accepts; a schema that breaks one makes every message of its channel undecodable there."""

_TYPES = ("boolean", "string", "number", "integer", "object", "array")
_SEAL = {
    "signer": {"type": "string", "description": "the sealing key (hex), on a sealed message"},
    "sig": {"type": "string", "description": "its Ed25519 signature (hex)"},
}
"""Fields a message sealed by the simulator carries (``node.sealed``)."""


def _obj(title: str, props: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {"type": "object", "title": title, "properties": props, "required": required}


def _tagged(kind: str, props: dict[str, Any], required: list[str], v: int = 1) -> dict[str, Any]:
    tag = {"type": {"type": "string", "const": kind}, "v": {"type": "integer", "const": v}}
    return _obj(kind, {**tag, **props}, ["type", "v", *required])


INT = {"type": "integer"}
NUM = {"type": "number"}
STR = {"type": "string"}
_EDGE = _obj("edge", {"i": INT, "j": INT}, ["i", "j"])
_ROBOT_POSE = _obj(
    "robot_pose", {"robot": INT, "x": NUM, "y": NUM, "theta": NUM}, ["robot", "x", "y", "theta"]
)
_OVERRIDES: dict[tuple[str, str], dict[str, Any]] = {
    ("proximity", "edges"): {"type": "array", "items": _EDGE},
    ("robot_states", "poses"): {"type": "array", "items": _ROBOT_POSE},
}
_OPTIONAL = {("proximity", "delay_s"), ("ground_truth", "keyframe")}
"""Fields ``to_json`` leaves out (a zero delay, a ground truth between keyframes)."""


def _message_schema(cls: type[messages.Message]) -> dict[str, Any]:
    """The schema of a ``node.messages`` type, from its dataclass annotations."""
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = {}
    required: list[str] = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if type(None) in typing.get_args(tp) and len(args) == 1:
            tp = args[0]  # left out when None
        props[f.name] = _OVERRIDES.get((cls.TYPE, f.name)) or schema_of(tp)
        if (cls.TYPE, f.name) not in _OPTIONAL:
            required.append(f.name)
    return _tagged(cls.TYPE, {**props, **_SEAL}, required, messages.WIRE_VERSION)


UNDECODABLE_SCHEMA: dict[str, Any] = _obj(
    "undecodable",
    {
        "undecodable": STR,
        "detail": STR,
        "hex": STR,
        "truncated": INT,
    },
    ["undecodable", "hex"],
)

CONTROL_SCHEMA = _tagged("control", {"command": STR, "t": NUM, "wall_s": NUM, **_SEAL}, ["command"])

_TX_VIEW = _obj(
    "tx",
    {
        "tx_id": STR,
        "kind": INT,
        "sender": INT,
        "nonce": INT,
        "signature": STR,
        "proposal": _obj(
            "proposal",
            {
                "scene": STR,
                "sender": INT,
                "sender_keyframe": INT,
                "receiver": INT,
                "receiver_keyframe": INT,
                "transform": {"type": "array", "items": NUM, "minItems": 3, "maxItems": 3},
                "covariance": {"type": "array", "items": NUM, "minItems": 9, "maxItems": 9},
                "sender_pose": {"type": "array", "items": NUM, "minItems": 3, "maxItems": 3},
                "receiver_pose": {"type": "array", "items": NUM, "minItems": 3, "maxItems": 3},
                "descriptor": STR,
            },
            ["scene", "sender", "sender_keyframe", "receiver", "receiver_keyframe", "transform"],
        ),
        "odometry": _obj(
            "odometry", {"first_keyframe": INT, "increments": INT}, ["first_keyframe", "increments"]
        ),
        "payload_error": STR,
        "payload": STR,
    },
    ["tx_id", "kind", "sender", "nonce", "signature"],
)
_BLOCK_FIELDS = {
    "hash": STR,
    "height": INT,
    "parent_hash": STR,
    "timestamp_ms": INT,
    "signer": INT,
    "difficulty": INT,
    "tx_root": STR,
    "state_root": STR,
    "signature": STR,
    "transactions": {"type": "array", "items": _TX_VIEW},
}


def _view(kind: str, props: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return _obj(kind, {"type": {"type": "string", "const": kind}, **props}, ["type", *required])


BINARY_SCHEMAS: dict[str, dict[str, Any]] = {
    "tx": _view("tx", _TX_VIEW["properties"], _TX_VIEW["required"]),
    "block": _view("block", _BLOCK_FIELDS, list(_BLOCK_FIELDS)),
    "head": _view(
        "head",
        {
            "robot": INT,
            "height": INT,
            "hash": STR,
            "total_difficulty": INT,
            "pose_graph": {
                "type": "array",
                "items": _obj("entry", {"robot": INT, "keyframes": INT}, ["robot", "keyframes"]),
            },
        },
        ["robot", "height", "hash", "total_difficulty", "pose_graph"],
    ),
    "posegraph": _view(
        "posegraph",
        {
            "owner": INT,
            "first_keyframe": INT,
            "count": INT,
            "odometry": {
                "type": "array",
                "items": _obj(
                    "step", {"dx": NUM, "dy": NUM, "dtheta": NUM}, ["dx", "dy", "dtheta"]
                ),
            },
            "signature": STR,
        },
        ["owner", "first_keyframe", "count", "odometry", "signature"],
    ),
}
"""Schemas of the JSON views of the binary payloads (``node.wire.payload_to_json``)."""

KIND_SCHEMAS: dict[str, list[dict[str, Any]]] = {
    "clock": [_message_schema(messages.ClockTick)],
    "proximity": [_message_schema(messages.ProximityGraph)],
    "groundtruth": [
        _message_schema(messages.GroundTruth),
        _message_schema(messages.RobotStates),
    ],
    "sensor": [
        _message_schema(messages.KeyframeMsg),
        _message_schema(messages.SceneObservation),
        _message_schema(messages.LoopClosureMeasurement),
    ],
    "run": [RunInfo.json_schema()],
    "control": [CONTROL_SCHEMA],
    "estimate": [Estimate.json_schema()],
    "status": [NodeStatus.json_schema()],
    **{topic: [schema] for topic, schema in BINARY_SCHEMAS.items()},
}
"""JSON Schemas of the message kinds of every topic (the last chunk of the key)."""


def _union(kinds: list[dict[str, Any]]) -> dict[str, Any]:
    """Every property of ``kinds``, for a viewer: a tag's constant dropped, types agreeing."""
    props: dict[str, Any] = {}
    for kind in kinds:
        for name, schema in kind["properties"].items():
            schema = {k: v for k, v in schema.items() if k != "const"}
            if name in props and props[name].get("type") != schema.get("type"):
                raise ValueError(f"{kind['title']}.{name}: type differs between kinds")
            props.setdefault(name, schema)
    return props


def topic_schema(topic: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of one topic kind: an object with the union of its
    kinds' properties (``oneOf`` its kinds and the undecodable record)."""
    kinds = [*KIND_SCHEMAS.get(topic, []), UNDECODABLE_SCHEMA]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"bftslam.{topic}",
        "type": "object",
        "properties": _union(kinds),
        "oneOf": kinds,
    }


def foxglove_problems(schema: dict[str, Any], path: str = "$") -> list[str]:
    """Where ``schema`` breaks ``FOXGLOVE_RULES`` (empty: Foxglove parses it)."""
    if schema.get("type") != "object" or not isinstance(schema.get("properties"), dict):
        return [f"{path}: not an object schema with properties"]
    out: list[str] = []
    for name, prop in schema["properties"].items():
        where = f"{path}.{name}"
        if "oneOf" in prop and "type" not in prop:
            if not all(isinstance(alt.get("const"), int | float) for alt in prop["oneOf"]):
                out.append(f"{where}: a oneOf of non-numeric alternatives")
            continue
        kind = prop.get("type")
        if kind not in _TYPES:
            out.append(f"{where}: type {kind!r}")
        elif kind == "string" and prop.get("contentEncoding") not in (None, "base64"):
            out.append(f"{where}: contentEncoding {prop['contentEncoding']!r}")
        elif kind == "object":
            out += foxglove_problems(prop, where)
        elif kind == "array":
            items = prop.get("items")
            item_kind = items.get("type") if isinstance(items, dict) else None
            if item_kind == "object":
                out += foxglove_problems(items, f"{where}[]")
            elif item_kind not in ("boolean", "string", "number", "integer"):
                out.append(f"{where}: array items of type {item_kind!r}")
    return out
