"""Run the dashboard: a read model fed live over Zenoh (or from a recording) behind uvicorn.

Live: ``LiveFeed`` subscribes to ``bftslam/<swarm>/**`` on a ``ZenohTransport``. Following the
project's Zenoh rule, the callback never blocks: it only ``put_nowait``s ``(key, payload, wall
time)`` on a bounded queue (a full queue is counted as the drop ``queue_full``); one feeder thread
ingests into the ``ReadModel``. The feed is a resource of the app's lifespan, so it starts and
stops with the server.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from types import TracebackType

import uvicorn
from fastapi import FastAPI

from dashboard.read_model import ReadModel
from node.keys import Keys
from node.transport.base import Transport

log = logging.getLogger("bftslam.dashboard")

QUEUE_SIZE = 65536


class LiveFeed:
    """``with LiveFeed(transport, keys, model):`` feeds ``model`` from ``keys.everything``.

    Leaving the block stops the feeder thread and closes ``transport``.
    """

    def __init__(
        self, transport: Transport, keys: Keys, model: ReadModel, queue_size: int = QUEUE_SIZE
    ) -> None:
        self._transport = transport
        self._keys = keys
        self._model = model
        self._queue: queue.Queue[tuple[str, bytes, float] | None] = queue.Queue(queue_size)
        self._thread = threading.Thread(target=self._run, name="dashboard-feed", daemon=True)

    def on_sample(self, key: str, payload: bytes) -> None:
        """Zenoh callback: enqueue only (never blocks)."""
        try:
            self._queue.put_nowait((key, bytes(payload), time.time()))
        except queue.Full:
            self._model.count_drop("queue_full")

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            self._model.ingest(*item)

    def __enter__(self) -> LiveFeed:
        self._thread.start()
        self._transport.subscribe(self._keys.everything, self.on_sample)
        log.info("dashboard subscribed to %s", self._keys.everything)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            self._transport.close()
        finally:
            while True:  # make room for the stop marker: pending samples are dropped
                try:
                    self._queue.put_nowait(None)
                    break
                except queue.Full:
                    with contextlib.suppress(queue.Empty):
                        self._queue.get_nowait()
            self._thread.join(timeout=5.0)


def serve(app: FastAPI, host: str, port: int) -> None:
    """Serve ``app`` with uvicorn until SIGINT / SIGTERM (uvicorn handles both)."""
    config = uvicorn.Config(app, host=host, port=port, log_level="info", access_log=False)
    uvicorn.Server(config).run()
