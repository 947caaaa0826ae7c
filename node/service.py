"""The node process: a ``NodeRuntime`` driven over Zenoh by one runtime loop.

Zenoh callbacks only put ``(kind, ...)`` tuples on a bounded inbox (``put_nowait``; a full inbox
drops and counts, so zenoh's threads never stall). The loop thread takes them one at a time,
hands them to the runtime, and executes the actions the runtime queued (publications and
requests). Replies to our requests come back through the same inbox. On stop (SIGINT/SIGTERM
or a ``finish`` control message) the runtime publishes its final map and status, the mempool is
saved, and the session closes.
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass
from functools import partial
from typing import Any

from node.runtime import NodeRuntime, Publish, Request
from node.transport.base import IncomingQuery
from node.transport.zenoh_adapter import ZenohTransport

log = logging.getLogger("bftslam.node")

INBOX_SIZE = 100_000


@dataclass
class ServiceStats:
    """Counters of the driver (the runtime keeps its own)."""

    inbox_dropped: int = 0
    handled: int = 0


class NodeService:
    """Bind a runtime to a Zenoh transport; ``run(stop)`` blocks until ``stop`` is set."""

    def __init__(self, runtime: NodeRuntime, transport: ZenohTransport) -> None:
        self.runtime = runtime
        self.transport = transport
        self.inbox: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=INBOX_SIZE)
        self.stats = ServiceStats()
        self._lock = threading.Lock()

    def _offer(self, item: tuple[Any, ...]) -> None:
        try:
            self.inbox.put_nowait(item)
        except queue.Full:
            with self._lock:
                self.stats.inbox_dropped += 1

    def start(self) -> None:
        """Declare subscriptions and queryables (callbacks only enqueue)."""
        for expr in self.runtime.subscriptions():
            self.transport.subscribe(
                expr, lambda key, payload: self._offer(("sample", key, payload))
            )
        for key in self.runtime.queryables():
            self.transport.serve(key, lambda query: self._offer(("query", query)))

    def run(self, stop: threading.Event) -> None:
        """The runtime loop."""
        runtime = self.runtime
        runtime.announce()
        self._flush()
        while not stop.is_set():
            try:
                item = self.inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                self._dispatch(item)
            except Exception:  # a bug must not take the robot's node down; it is logged loudly
                runtime.counters["runtime_errors"] += 1
                log.exception("robot %d: error while handling %s", runtime.robot, item[0])
            self._flush()
        if not runtime.finished:
            runtime.finish()
        runtime.counters["inbox_dropped"] = self.stats.inbox_dropped
        self._flush()

    def _dispatch(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        self.stats.handled += 1
        if kind == "sample":
            self.runtime.handle(item[1], item[2])
        elif kind == "query":
            query: IncomingQuery = item[1]
            try:
                for reply in self.runtime.handle_query(query.key, query.payload):
                    query.reply(reply)
            finally:
                query.finish()
        elif kind == "reply":
            self.runtime.handle_reply(item[1], item[2])
        elif kind == "done":
            self.runtime.handle_reply_done(item[1])

    def _flush(self) -> None:
        for action in self.runtime.drain():
            if isinstance(action, Publish):
                self.transport.publish(action.key, action.payload)
            elif isinstance(action, Request):
                self.transport.request(
                    action.key,
                    action.payload,
                    partial(self._on_reply, action.tag),
                    partial(self._offer, ("done", action.tag)),
                    timeout_s=5.0,
                )

    def _on_reply(self, tag: str, _key: str, payload: bytes) -> None:
        self._offer(("reply", tag, payload))
