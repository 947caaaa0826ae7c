"""Run the dashboard: a read model fed live over Zenoh (or from a recording) behind uvicorn.

Live: ``LiveFeed`` subscribes to ``bftslam/<swarm>/**`` on a ``ZenohTransport``. Following the
project's Zenoh rule, the callbacks never block: they only ``put_nowait`` on one bounded queue
(a full queue is counted as the drop ``queue_full``); one feeder thread ingests into the
``ReadModel``. The same thread runs ``dashboard.chain_sync.ChainSync``: every ``SYNC_TICK_S`` it
sends the due requests to the nodes' ``chain`` queryables (``Transport.request``), whose replies
come back through the queue. The feed is a resource of the app's lifespan, so it starts and
stops with the server. Queue items::

    ("sample", key, payload, wall time)    a publication
    ("reply", robot, payload)              one reply of robot's chain queryable
    ("done", robot)                        robot's reply stream ended
    None                                   stop
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from types import TracebackType
from typing import Any

import uvicorn
from fastapi import FastAPI

from dashboard.chain_sync import ChainRequest, ChainSync
from dashboard.read_model import ReadModel
from node.errors import NodeError
from node.keys import Keys
from node.transport.base import Transport

log = logging.getLogger("bftslam.dashboard")

QUEUE_SIZE = 65536
SYNC_TICK_S = 0.1
"""How often the feeder looks for nodes whose head changed."""


class LiveFeed:
    """``with LiveFeed(transport, keys, model):`` feeds ``model`` from ``keys.everything`` and,
    with ``chain_sync`` (default), fetches every node's canonical chain from its queryable.

    Leaving the block stops the feeder thread and closes ``transport``.
    """

    def __init__(
        self,
        transport: Transport,
        keys: Keys,
        model: ReadModel,
        queue_size: int = QUEUE_SIZE,
        chain_sync: ChainSync | bool = True,
    ) -> None:
        self._transport = transport
        self._keys = keys
        self._model = model
        self._queue: queue.Queue[tuple[Any, ...] | None] = queue.Queue(queue_size)
        self._thread = threading.Thread(target=self._run, name="dashboard-feed", daemon=True)
        if chain_sync is True:
            chain_sync = ChainSync(model, keys)
        self.chain_sync: ChainSync | None = chain_sync or None

    def _offer(self, item: tuple[Any, ...]) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self._model.count_drop("queue_full")

    def on_sample(self, key: str, payload: bytes) -> None:
        """Zenoh callback: enqueue only (never blocks)."""
        self._offer(("sample", key, bytes(payload), time.time()))

    def _run(self) -> None:
        next_sync = 0.0
        while True:
            try:
                item = self._queue.get(timeout=SYNC_TICK_S)
            except queue.Empty:
                item = ("tick",)
            if item is None:
                return
            try:
                self._handle(item)
                now = time.monotonic()
                if self.chain_sync is not None and now >= next_sync:
                    next_sync = now + SYNC_TICK_S
                    for request in self.chain_sync.due(now):
                        self._send(self.chain_sync, request)
            except Exception as exc:  # the feeder must outlive anything one item does
                self._model.count_drop(f"feed:{type(exc).__name__}")
                log.exception("dashboard feeder")

    def _handle(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "sample":
            self._model.ingest(item[1], item[2], item[3])
        elif kind == "reply" and self.chain_sync is not None:
            self.chain_sync.on_reply(item[1], item[2])
        elif kind == "done" and self.chain_sync is not None:
            self.chain_sync.on_done(item[1], time.monotonic())

    def _send(self, sync: ChainSync, request: ChainRequest) -> None:
        robot = request.robot

        def on_reply(_key: str, payload: bytes) -> None:
            self._offer(("reply", robot, bytes(payload)))

        def on_done() -> None:
            self._offer(("done", robot))

        try:
            self._transport.request(request.key, request.payload, on_reply, on_done, sync.timeout_s)
        except NodeError as exc:  # TransportError: the transport is closing
            log.debug("chain request to node %d failed: %s", robot, exc)
            sync.on_done(robot, time.monotonic())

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
