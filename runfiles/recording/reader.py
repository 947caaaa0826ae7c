"""``read_run``: a recording's messages back, in log-time order, also from an unfinished file."""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from mcap.reader import NonSeekingReader, make_reader

log = logging.getLogger(__name__)


DERIVED_SCHEMA_PREFIX = "foxglove."
"""Channels whose schema is one of Foxglove's were derived by the recorder (for a viewer)."""


def read_run(path: str | Path, derived: bool = False) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Yield ``(topic, log_time_ns, message)`` of a recording in log-time order: the swarm's
    messages, and with ``derived`` also the channels derived for Foxglove.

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
            for schema, channel, message in records:
                if derived or not _is_derived(schema):
                    yield channel.topic, message.log_time, _decode_stored(message.data)
            return
        stream.seek(0)
        yield from _read_unfinished(stream, derived)


def _is_derived(schema: Any) -> bool:
    return schema is not None and schema.name.startswith(DERIVED_SCHEMA_PREFIX)


def _read_unfinished(stream: IO[bytes], derived: bool) -> Iterator[tuple[str, int, dict[str, Any]]]:
    out: list[tuple[str, int, dict[str, Any]]] = []
    try:
        for schema, channel, message in NonSeekingReader(stream).iter_messages(
            log_time_order=False
        ):
            if derived or not _is_derived(schema):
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
