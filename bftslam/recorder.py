"""The run recorder: every message of a swarm's key space into one MCAP file (like a rosbag).

File layout (``RunWriter``): one MCAP channel per Zenoh key (topic = the key, e.g.
``bftslam/lab/robot/3/sensor``), ``message_encoding = "json"``; each channel's schema is the
JSON Schema of its topic kind (``bftslam.sensor``, ...), a ``oneOf`` with one sub-schema per
message kind the topic carries (``keyframe``, ``scene``, ``loop_closure`` on ``sensor``) plus
the ``undecodable`` record. ``log_time`` is the wall-clock receive time (ns since the Unix epoch),
``publish_time`` the message's simulated time ``t`` in ns when it has one, else ``log_time``.

Payloads: JSON topics (``JSON_TOPICS``) are parsed and stored as they are; binary topics
(``BINARY_TOPICS``) go through ``node.wire.payload_to_json(topic, payload)``. A payload that
fails is stored on its channel as ``{"undecodable": reason, "detail": text, "hex": payload}``
and counted by ``reason`` (``bad_json``, ``not_object``, ``decode_error``, ``no_decoder``,
``unknown_topic``); nothing crashes the recorder.

Threads (``Recorder``): the transport's callbacks only enqueue ``(key, payload, log_time)`` on a
bounded queue (``put_nowait``; a full queue drops and counts); one writer thread decodes and
writes. ``stop`` drains the queue and finishes the file (summary and index records).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import math
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import Writer

from node import messages
from node.keys import Keys

log = logging.getLogger(__name__)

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
BINARY_TOPICS = ("tx", "block", "head", "posegraph")
PROFILE = "bftslam"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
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


# -- schemas ---------------------------------------------------------------------------------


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

_RUN_FIELDS = ("swarm", "robots", "byzantine", "attack", "mode", "duration_s", "seed", "speed")
_ESTIMATE_FIELDS = ("robot", "t", "mode", "anchor", "poses", "included", "excluded", "final")
_STATUS_FIELDS = ("robot", "t", "full", "mode", "head", "state_root", "balances", "reputation")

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
    "run": [_object_schema("run", _RUN_FIELDS)],
    "control": [_object_schema("control", ("command",))],
    "estimate": [_object_schema("estimate", _ESTIMATE_FIELDS)],
    "status": [_object_schema("status", _STATUS_FIELDS)],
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


def sim_time_ns(message: Mapping[str, Any]) -> int | None:
    """The message's simulated time ``t`` (s) in ns, ``None`` when absent or invalid."""
    t = message.get("t")
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) or t < 0:
        return None
    return round(t * 1e9)


# -- writer ----------------------------------------------------------------------------------


class RunWriter:
    """MCAP writer of a run: one channel per key, a JSON Schema per topic kind.

    ``write(topic, message, log_time_ns)`` stores the dict ``message`` as compact JSON. Not
    thread-safe: one thread owns it (the recorder's writer thread, or a test). Use as a context
    manager or call ``close`` (which writes the MCAP summary; idempotent).
    """

    def __init__(self, path: str | Path, chunk_size: int = 512 * 1024) -> None:
        self.path = Path(path)
        self._stream: IO[bytes] = self.path.open("wb")
        self._writer = Writer(self._stream, chunk_size=chunk_size)
        self._writer.start(profile=PROFILE, library="bftslam.recorder")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self.messages = 0
        self.bytes = 0
        self._closed = False

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def channels(self) -> int:
        """Number of channels (distinct keys) written so far."""
        return len(self._channels)

    def _channel(self, topic: str) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            kind = topic.rsplit("/", 1)[-1]
            schema = self._schemas.get(kind)
            if schema is None:
                data = json.dumps(topic_schema(kind), separators=(",", ":")).encode()
                schema = self._writer.register_schema(f"bftslam.{kind}", SCHEMA_ENCODING, data)
                self._schemas[kind] = schema
            channel = self._writer.register_channel(topic, MESSAGE_ENCODING, schema)
            self._channels[topic] = channel
        return channel

    def write(
        self,
        topic: str,
        message: Mapping[str, Any],
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> int:
        """Append ``message`` on channel ``topic``; return the bytes of its JSON.

        ``publish_time_ns`` defaults to ``sim_time_ns(message)``, else ``log_time_ns``. Raises
        ``ValueError`` when ``message`` is not JSON-serialisable (e.g. NaN), before writing.
        """
        if self._closed:
            raise ValueError(f"{self.path}: run writer is closed")
        data = json.dumps(message, separators=(",", ":"), allow_nan=False).encode()
        if publish_time_ns is None:
            publish_time_ns = sim_time_ns(message)
        channel = self._channel(topic)
        self._sequence += 1
        self._writer.add_message(
            channel_id=channel,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence=self._sequence & 0xFFFFFFFF,
        )
        self.messages += 1
        self.bytes += len(data)
        return len(data)

    def close(self) -> None:
        """Finish the MCAP file (summary, indexes) and close it."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()


def read_run(path: str | Path) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Yield ``(topic, log_time_ns, message)`` of a recording in log-time order.

    A file without its summary (recorder killed) is read sequentially up to the last complete
    chunk. Messages whose data is not a JSON object are yielded as ``{"undecodable": ...}``.
    Raises ``OSError`` when the file cannot be opened and ``ValueError`` when it is not MCAP.
    """
    p = Path(path)
    with p.open("rb") as stream:
        if stream.read(8) != b"\x89MCAP0\r\n":
            raise ValueError(f"{p}: not an MCAP file")
        stream.seek(0)
        reader = make_reader(stream)
        try:
            summary = reader.get_summary()
        except Exception:
            summary = None
        if summary is not None:
            records = reader.iter_messages(log_time_order=True)
            for _schema, channel, message in records:
                yield channel.topic, message.log_time, _decode_stored(message.data)
            return
        stream.seek(0)
        yield from _read_unfinished(stream)


def _read_unfinished(stream: IO[bytes]) -> Iterator[tuple[str, int, dict[str, Any]]]:
    out: list[tuple[str, int, dict[str, Any]]] = []
    try:
        for _schema, channel, message in NonSeekingReader(stream).iter_messages(
            log_time_order=False
        ):
            out.append((channel.topic, message.log_time, _decode_stored(message.data)))
    except Exception as exc:
        log.warning("recording ends early (%s); read %d messages", type(exc).__name__, len(out))
    out.sort(key=lambda item: item[1])
    yield from out


def _decode_stored(data: bytes) -> dict[str, Any]:
    try:
        value = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError):
        return {"undecodable": "bad_json", "hex": data.hex()}
    if not isinstance(value, dict):
        return {"undecodable": "not_object", "hex": data.hex()}
    return value


# -- recorder --------------------------------------------------------------------------------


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


@dataclass(frozen=True, slots=True)
class RecordSummary:
    """What a recording holds: ``messages`` written, their JSON ``bytes``, ``channels``,
    ``dropped`` (queue full or write errors) and ``undecodable`` counts by reason."""

    path: Path
    messages: int
    bytes: int
    channels: int
    dropped: int
    undecodable: dict[str, int] = field(default_factory=dict)

    def line(self) -> str:
        """One-line human summary."""
        bad = sum(self.undecodable.values())
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(self.undecodable.items()))
        extra = f" ({reasons})" if reasons else ""
        return (
            f"recorded {self.messages} messages ({self.bytes} bytes) on {self.channels} channels "
            f"to {self.path}; dropped {self.dropped}; undecodable {bad}{extra}"
        )


_STOP = object()


class Recorder:
    """Records ``bftslam/<swarm>/**`` into an MCAP file from any ``Transport``.

    ``start()`` opens the file and the writer thread; subscribe ``on_sample`` to ``key_expr``;
    ``stop()`` (after the transport stopped delivering) drains the queue, finishes the file and
    returns the ``RecordSummary``. ``on_sample`` never blocks: it enqueues or counts a drop.
    """

    def __init__(self, swarm: str, out: str | Path, queue_size: int = 65536) -> None:
        self.keys = Keys(swarm)
        self.out = Path(out)
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._dropped = 0
        self._undecodable: Counter[str] = Counter()
        self._writer: RunWriter | None = None
        self._thread: threading.Thread | None = None
        self._summary: RecordSummary | None = None

    @property
    def key_expr(self) -> str:
        """The key expression to subscribe: ``bftslam/<swarm>/**``."""
        return self.keys.everything

    @property
    def started(self) -> bool:
        """True once ``start`` opened the file."""
        return self._writer is not None

    @property
    def dropped(self) -> int:
        """Messages lost so far (queue full, write errors)."""
        with self._lock:
            return self._dropped

    def start(self) -> None:
        """Create the file and start the writer thread; raise ``OSError`` if it cannot."""
        self._writer = RunWriter(self.out)
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()

    def on_sample(self, key: str, payload: bytes) -> None:
        """Transport callback: enqueue with the wall-clock receive time; never blocks."""
        try:
            self._queue.put_nowait((key, payload, time.time_ns()))
        except queue.Full:
            with self._lock:
                self._dropped += 1

    def _run(self) -> None:
        writer = self._writer
        assert writer is not None
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            key, payload, log_time = item
            self._write_one(writer, key, payload, log_time)

    def _write_one(self, writer: RunWriter, key: str, payload: bytes, log_time: int) -> None:
        parsed = self.keys.parse(key)
        topic = None if parsed is None else parsed[1]
        try:
            record = decode_payload(topic, payload)
            try:
                writer.write(key, record, log_time)
                return
            except ValueError as exc:
                raise Undecodable("not_json", str(exc)) from None
        except Undecodable as bad:
            with self._lock:
                self._undecodable[bad.reason] += 1
            record = undecodable_record(bad.reason, bad.detail, payload)
        except Exception:
            log.exception("recorder: cannot write a message on %s", key)
            with self._lock:
                self._dropped += 1
            return
        try:
            writer.write(key, record, log_time, publish_time_ns=log_time)
        except Exception:
            log.exception("recorder: cannot write a message on %s", key)
            with self._lock:
                self._dropped += 1

    def stop(self) -> RecordSummary:
        """Drain the queue, finish and close the file, return the summary (idempotent)."""
        if self._summary is not None:
            return self._summary
        writer = self._writer
        if writer is None:
            raise RuntimeError("recorder was not started")
        if self._thread is not None:
            self._queue.put(_STOP)
            self._thread.join()
        writer.close()
        with self._lock:
            self._summary = RecordSummary(
                path=self.out,
                messages=writer.messages,
                bytes=writer.bytes,
                channels=writer.channels,
                dropped=self._dropped,
                undecodable=dict(self._undecodable),
            )
        return self._summary
