"""The JSON Schemas of a recording's channels: one per topic kind (the last chunk of the key).

Each channel's schema is the JSON Schema of its topic kind (``bftslam.sensor``, ...), a
``oneOf`` with one sub-schema per message kind the topic carries (``keyframe``, ``scene``,
``loop_closure`` on ``sensor``) plus the ``undecodable`` record.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from node import messages
from node.documents import Estimate, NodeStatus, RunInfo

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


def _object_schema(kind: str, required: tuple[str, ...]) -> dict[str, Any]:
    props: dict[str, Any] = {name: {} for name in required}
    props["type"] = {"const": kind}
    props["v"] = {"const": messages.WIRE_VERSION}
    return {
        "title": kind,
        "type": "object",
        "properties": props,
        "required": ["type", "v", *required],
    }


def _message_schema(cls: type[messages.Message]) -> dict[str, Any]:
    names = tuple(f.name for f in dataclasses.fields(cls))
    return _object_schema(cls.TYPE, names)


UNDECODABLE_SCHEMA: dict[str, Any] = {
    "title": "undecodable",
    "type": "object",
    "properties": {
        "undecodable": {"type": "string"},
        "detail": {"type": "string"},
        "hex": {"type": "string"},
        "truncated": {"type": "integer"},
    },
    "required": ["undecodable", "hex"],
}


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
    "control": [_object_schema("control", ("command",))],
    "estimate": [Estimate.json_schema()],
    "status": [NodeStatus.json_schema()],
    **{
        topic: [{"title": topic, "type": "object", "description": "node.wire.payload_to_json"}]
        for topic in BINARY_TOPICS
    },
}
"""JSON Schemas of the message kinds of every topic (the last chunk of the key)."""


def topic_schema(topic: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of one topic kind: ``oneOf`` its kinds + undecodable."""
    kinds = KIND_SCHEMAS.get(topic, [{"title": "unknown", "type": "object"}])
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"bftslam.{topic}",
        "oneOf": [*kinds, UNDECODABLE_SCHEMA],
    }
