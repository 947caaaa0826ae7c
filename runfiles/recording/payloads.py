"""Decoding a payload into the JSON object a recording stores for it.

JSON topics (``JSON_TOPICS``) are parsed and stored as they are; binary topics
(``BINARY_TOPICS``) go through ``node.wire.payload_to_json(topic, payload)``. A payload that
fails raises ``Undecodable`` with a ``reason`` (``bad_json``, ``not_object``, ``decode_error``,
``no_decoder``, ``unknown_topic``), and is stored as ``undecodable_record``.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable
from typing import Any

from runfiles.recording.schemas import BINARY_TOPICS, JSON_TOPICS

MAX_PAYLOAD_HEX = 1 << 20
"""Undecodable payloads longer than this many bytes are stored truncated (``"truncated": n``)."""

BinaryDecoder = Callable[[str, bytes], dict[str, Any]]


def binary_to_json(topic: str, payload: bytes) -> dict[str, Any]:
    """``node.wire.payload_to_json(topic, payload)``; ``topic`` is ``tx``, ``block``, ...

    Resolved at call time so the recorder runs (and counts ``no_decoder``) without it.
    """
    wire = importlib.import_module("node.wire")
    result: dict[str, Any] = wire.payload_to_json(topic, payload)
    return result


def _reject_constant(name: str) -> Any:
    raise ValueError(f"non-finite number {name}")


class Undecodable(Exception):
    """A payload the recorder stores as undecodable; ``reason`` is a short code."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


def decode_payload(topic: str | None, payload: bytes) -> dict[str, Any]:
    """The JSON object recorded for ``payload`` of topic kind ``topic``; raise ``Undecodable``."""
    if topic in JSON_TOPICS:
        try:
            value = json.loads(payload.decode("utf-8"), parse_constant=_reject_constant)
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise Undecodable("bad_json", f"{type(exc).__name__}: {exc}") from None
        if not isinstance(value, dict):
            raise Undecodable("not_object", f"JSON {type(value).__name__}, not an object")
        return value
    if topic in BINARY_TOPICS:
        try:
            decoded = binary_to_json(topic, payload)
        except ImportError as exc:
            raise Undecodable("no_decoder", f"node.wire unavailable: {exc}") from None
        except Exception as exc:
            raise Undecodable("decode_error", " ".join(str(exc).split())[:200]) from None
        if not isinstance(decoded, dict):
            raise Undecodable("decode_error", f"decoder returned {type(decoded).__name__}")
        return decoded
    raise Undecodable("unknown_topic", f"no recorder format for topic {topic!r}")


def undecodable_record(reason: str, detail: str, payload: bytes) -> dict[str, Any]:
    """``{"undecodable": reason, "detail": detail, "hex": payload hex}`` (hex capped)."""
    record: dict[str, Any] = {"undecodable": reason, "detail": detail}
    if len(payload) > MAX_PAYLOAD_HEX:
        record["truncated"] = len(payload)
        payload = payload[:MAX_PAYLOAD_HEX]
    record["hex"] = payload.hex()
    return record
