"""``RunWriter``: a run's messages into one MCAP file (like a rosbag).

File layout: one MCAP channel per Zenoh key (topic = the key, e.g.
``bftslam/lab/robot/3/sensor``), ``message_encoding = "json"``; each channel's schema is the
JSON Schema of its topic kind (``runfiles.recording.schemas``). ``write_derived`` adds the
channels derived for Foxglove (``runfiles.recording.foxglove``: ``foxglove.PosesInFrame`` and
``foxglove.SceneUpdate`` schemas, under ``bftslam/<swarm>/foxglove/``).

Times: ``log_time`` is the wall-clock receive time (ns since the Unix epoch: the order messages
arrived in, which readers sort by), ``publish_time`` the message's simulated time ``t`` in ns
when it has one, else ``log_time``. A viewer that plays a recording by simulated time orders by
``publish_time`` (Foxglove: its timestamp setting), the derived channels also carry it in their
``timestamp`` fields.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.writer import Writer

from runfiles.recording.foxglove import SCHEMAS as FOXGLOVE_SCHEMAS
from runfiles.recording.schemas import MESSAGE_ENCODING, PROFILE, SCHEMA_ENCODING, topic_schema


def sim_time_ns(message: Mapping[str, Any]) -> int | None:
    """The message's simulated time ``t`` (s) in ns, ``None`` when absent or invalid."""
    t = message.get("t")
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) or t < 0:
        return None
    return round(t * 1e9)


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
        """Messages of the swarm written (``derived``: messages of the derived channels)."""
        self.bytes = 0
        self.derived = 0
        self._derived_channels: set[str] = set()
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
        """Number of channels (distinct keys) of the swarm written so far."""
        return len(self._channels) - len(self._derived_channels)

    def _channel(self, topic: str, schema_name: str | None = None) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            if schema_name is None:
                kind = topic.rsplit("/", 1)[-1]
                name, body = f"bftslam.{kind}", topic_schema(kind)
            else:
                name, body = schema_name, FOXGLOVE_SCHEMAS[schema_name]
            schema = self._schemas.get(name)
            if schema is None:
                data = json.dumps(body, separators=(",", ":")).encode()
                schema = self._writer.register_schema(name, SCHEMA_ENCODING, data)
                self._schemas[name] = schema
            channel = self._writer.register_channel(topic, MESSAGE_ENCODING, schema)
            self._channels[topic] = channel
        return channel

    def write_derived(
        self,
        topic: str,
        schema_name: str,
        message: Mapping[str, Any],
        log_time_ns: int,
        publish_time_ns: int,
    ) -> int:
        """Append a derived ``message`` (schema ``schema_name``, e.g. ``foxglove.SceneUpdate``)."""
        data = self._encode(message)
        channel = self._channel(topic, schema_name)
        self._derived_channels.add(topic)
        self.derived += 1
        return self._add(channel, data, log_time_ns, publish_time_ns, derived=True)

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
        data = self._encode(message)
        if publish_time_ns is None:
            publish_time_ns = sim_time_ns(message)
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        return self._add(self._channel(topic), data, log_time_ns, publish)

    def _encode(self, message: Mapping[str, Any]) -> bytes:
        if self._closed:
            raise ValueError(f"{self.path}: run writer is closed")
        return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()

    def _add(
        self,
        channel: int,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int,
        derived: bool = False,
    ) -> int:
        self._sequence += 1
        self._writer.add_message(
            channel_id=channel,
            log_time=log_time_ns,
            data=data,
            publish_time=publish_time_ns,
            sequence=self._sequence & 0xFFFFFFFF,
        )
        if not derived:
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
