"""Graceful shutdown of long-running commands on SIGINT / SIGTERM."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType


@contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """Yield an ``Event`` set by SIGINT or SIGTERM; the previous handlers are restored on exit.

    Must be entered on the main thread (Python delivers signals there). The handler only sets
    the event, so the command can flush and close its resources in order.
    """
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
