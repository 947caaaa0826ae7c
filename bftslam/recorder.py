"""The run recorder: every message of a swarm's key space into one MCAP file (like a rosbag).

The file format (channels, schemas, times, payload decoding) is ``runfiles.recording``'s. A
payload that fails to decode is stored on its channel as ``{"undecodable": reason, "detail":
text, "hex": payload}`` and counted by ``reason``; nothing crashes the recorder.

Threads (``Recorder``): the transport's callbacks only enqueue ``(key, payload, log_time)`` on a
bounded queue (``put_nowait``; a full queue drops and counts); one writer thread decodes and
writes. ``stop`` drains the queue and finishes the file (summary and index records).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from node.keys import Keys
from runfiles.recording.foxglove import FoxgloveDeriver
from runfiles.recording.payloads import Undecodable, decode_payload, undecodable_record
from runfiles.recording.writer import RunWriter, sim_time_ns

log = logging.getLogger(__name__)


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
        self._deriver = FoxgloveDeriver(self.keys.prefix)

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
            except ValueError as exc:
                raise Undecodable("not_json", str(exc)) from None
            self._write_derived(writer, key, record, log_time)
            return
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

    def _write_derived(
        self, writer: RunWriter, key: str, record: dict[str, Any], log_time: int
    ) -> None:
        """The Foxglove channels derived from ``record`` (``runfiles.recording.foxglove``)."""
        publish = sim_time_ns(record)
        for topic, schema, message in self._deriver.derive(key, record):
            try:
                writer.write_derived(
                    topic, schema, message, log_time, log_time if publish is None else publish
                )
            except ValueError:
                with self._lock:
                    self._undecodable["derived"] += 1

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
