"""The node process: a ``NodeRuntime`` driven over Zenoh by one runtime loop.

Zenoh callbacks only put ``(kind, ...)`` tuples on a bounded inbox (``put_nowait``; a full inbox
drops and counts, so zenoh's threads never stall), bounded in items and, per source, in bytes
(``INBOX_BYTES_PER_SOURCE``: one robot's flood never crowds out the others). The loop thread
takes them one at a time, hands them to the runtime, and executes the actions the runtime queued
(publications and requests). Replies to our requests come back through the same inbox.

Neighbour-only delivery: a follower thread takes each proximity graph as it arrives (the callback
also leaves it in a one-slot mailbox) and sets the per-neighbour subscribers of
``node.transport.neighbours`` to its neighbours (``node.runtime.proximity.neighbours_in``), so
the router sends this node only its neighbours' gossip. It runs ahead of the runtime loop, which
may still be handling what arrived before that graph: a peer's gossip that arrived before the
graph is handled while the runtime still has it in range, and nothing it sends after is queued.
The runtime's ``Listen`` actions say the same, later; the service need not act on them. What a
neighbour sent while subscribed and the runtime refuses as out of range all the same (sent
between the graph's arrival and the undeclaration) is counted ``out_of_range_in_flight`` as
well as ``dropped:out_of_range``.
On stop (SIGINT/SIGTERM or a ``finish`` control message) the runtime publishes its final map
and status, the mempool is saved, and the session closes.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
from collections import deque
from dataclasses import dataclass
from functools import partial
from typing import Any

from node.errors import NodeError
from node.messages import ProximityGraph
from node.runtime import NodeRuntime, Publish, Request
from node.runtime.proximity import neighbours_in
from node.transport.base import IncomingQuery
from node.transport.neighbours import NeighbourSubscriptions
from node.transport.zenoh_adapter import TransportError, ZenohTransport

log = logging.getLogger("bftslam.node")

INBOX_SIZE = 100_000
INBOX_FAST_BYTES_PER_SOURCE = 1 << 20
"""A source with more than this queued waits in the inbox's slow lane (``Inbox``)."""
INBOX_BYTES_PER_SOURCE = 16 << 20
"""Payload bytes queued at most per source: each publishing robot, the swarm topics, replies and
queries. A flood from one key (100,000 chunks of 18.5 KB were 1.8 GB) fills only its own share
and is dropped beyond it (``inbox_dropped``, ``inbox_dropped_bytes``); others still get in."""


class Inbox:
    """The runtime loop's inbox: bounded in items and, per source, in payload bytes, in two
    FIFO lanes. A source's items go to the fast lane while it has at most ``fast_bytes``
    queued, else (and while any of its items wait there) to the slow lane, which is served only
    when the fast lane is empty: a flooding source waits behind everyone else, each source's own
    order is kept, and the others' arrival order is untouched."""

    def __init__(self, max_items: int, max_bytes: int, fast_bytes: int) -> None:
        self.max_items, self.max_bytes, self.fast_bytes = max_items, max_bytes, fast_bytes
        self._fast: deque[tuple[object, int, tuple[Any, ...]]] = deque()
        self._slow: deque[tuple[object, int, tuple[Any, ...]]] = deque()
        self._in_slow: dict[object, int] = {}
        self.queued_bytes: dict[object, int] = {}
        self._items = 0
        self._cv = threading.Condition()

    def offer(self, source: object, size: int, item: tuple[Any, ...]) -> bool:
        """Queue ``item``; False (nothing queued) when the inbox or ``source``'s share is full."""
        with self._cv:
            held = self.queued_bytes.get(source, 0)
            if self._items >= self.max_items or held + size > self.max_bytes:
                return False
            self.queued_bytes[source] = held + size
            self._items += 1
            if held > self.fast_bytes or source in self._in_slow:
                self._slow.append((source, size, item))
                self._in_slow[source] = self._in_slow.get(source, 0) + 1
            else:
                self._fast.append((source, size, item))
            self._cv.notify()
            return True

    def take(self, timeout: float) -> tuple[Any, ...]:
        """The next item, fast lane first (``queue.Empty`` after ``timeout``)."""
        with self._cv:
            if not self._items:
                self._cv.wait(timeout)
            if not self._items:
                raise queue.Empty
            if self._fast:
                source, size, item = self._fast.popleft()
            else:
                source, size, item = self._slow.popleft()
                left = self._in_slow[source] - 1
                if left:
                    self._in_slow[source] = left
                else:
                    del self._in_slow[source]
            self.queued_bytes[source] -= size
            self._items -= 1
            return item

    def qsize(self) -> int:
        """Items queued."""
        with self._cv:
            return self._items


@dataclass
class ServiceStats:
    """Counters of the driver (the runtime keeps its own)."""

    inbox_dropped: int = 0
    inbox_dropped_bytes: int = 0
    handled: int = 0


class NodeService:
    """Bind a runtime to a Zenoh transport; ``run(stop)`` blocks until ``stop`` is set."""

    def __init__(self, runtime: NodeRuntime, transport: ZenohTransport) -> None:
        self.runtime = runtime
        self.transport = transport
        self.inbox = Inbox(INBOX_SIZE, INBOX_BYTES_PER_SOURCE, INBOX_FAST_BYTES_PER_SOURCE)
        self.stats = ServiceStats()
        self._lock = threading.Lock()
        self.neighbours = NeighbourSubscriptions(
            transport, runtime.peer_subscriptions, self._on_peer_sample
        )
        self._graph = b""
        self._proximity_key = runtime.keys.swarm_topic("proximity")
        self._graph_arrived = threading.Event()

    def _on_sample(self, key: str, payload: bytes) -> None:
        self._offer(("sample", key, payload))

    def _on_peer_sample(self, key: str, payload: bytes) -> None:
        self._offer(("peer", key, payload))

    def _on_proximity(self, key: str, payload: bytes) -> None:
        self._offer(("sample", key, payload))
        self._graph = payload  # the follower takes the latest one
        self._graph_arrived.set()

    def _follow_graphs(self, stop: threading.Event) -> None:
        """The follower thread: subscribe to the neighbours of each proximity graph as it
        arrives, ahead of the runtime loop (which may be busy with what arrived before it)."""
        robot, last_t = self.runtime.robot, -math.inf
        while not stop.is_set():
            if not self._graph_arrived.wait(0.2):
                continue
            self._graph_arrived.clear()
            try:  # only the simulator's sealed graphs steer the subscriptions (node.sealed)
                graph = self.runtime.ctx.sealed.open(self._proximity_key, self._graph)
            except NodeError:
                continue  # unsigned, forged or malformed: the runtime counts it in its turn
            if not isinstance(graph, ProximityGraph) or graph.t < last_t:
                continue
            last_t = graph.t
            try:
                self.neighbours.update(neighbours_in(graph, robot))
            except TransportError as exc:
                log.warning("robot %d: neighbour subscriptions: %s", robot, exc)

    def _offer(self, item: tuple[Any, ...]) -> None:
        source, size = self._footprint(item)
        if not self.inbox.offer(source, size, item):
            with self._lock:
                self.stats.inbox_dropped += 1
                self.stats.inbox_dropped_bytes += size

    @property
    def queued_bytes(self) -> dict[object, int]:
        """Source -> payload bytes in the inbox."""
        return self.inbox.queued_bytes

    def _footprint(self, item: tuple[Any, ...]) -> tuple[object, int]:
        """``(source, payload bytes)`` of an inbox item: a sample's publishing robot (``None``
        for the swarm topics), else the item's kind."""
        kind = item[0]
        if kind in ("sample", "peer"):
            parsed = self.runtime.keys.parse(item[1])
            return (parsed[0] if parsed is not None else None), len(item[2])
        if kind in ("reply", "done"):  # one source: a reply stream's end follows its replies
            return "reply", len(item[2]) if kind == "reply" else 0
        if kind == "query":
            return "query", len(getattr(item[1], "payload", b"") or b"")
        return kind, 0

    def _take(self, timeout: float) -> tuple[Any, ...]:
        """The next inbox item (``queue.Empty`` after ``timeout``)."""
        return self.inbox.take(timeout)

    def start(self) -> None:
        """Declare subscriptions and queryables (callbacks only enqueue)."""
        proximity = self.runtime.keys.swarm_topic("proximity")
        follow = self.runtime.config.proximity_filter
        for expr in self.runtime.subscriptions():
            on_sample = self._on_proximity if follow and expr == proximity else self._on_sample
            self.transport.subscribe(expr, on_sample)
        for key in self.runtime.queryables():
            self.transport.serve(key, lambda query: self._offer(("query", query)))

    def run(self, stop: threading.Event) -> None:
        """The runtime loop."""
        runtime = self.runtime
        follower = threading.Thread(
            target=self._follow_graphs, args=(stop,), name="neighbours", daemon=True
        )
        follower.start()
        runtime.announce()
        self._flush()
        while not stop.is_set():
            try:
                item = self._take(0.2)
            except queue.Empty:
                continue
            try:
                self._dispatch(item)
            except Exception:  # a bug must not take the robot's node down; it is logged loudly
                runtime.counters["runtime_errors"] += 1
                log.exception("robot %d: error while handling %s", runtime.robot, item[0])
            self._flush()
        follower.join()
        if not runtime.finished:
            runtime.finish()
        runtime.counters["inbox_dropped"] = self.stats.inbox_dropped
        runtime.counters["inbox_dropped_bytes"] = self.stats.inbox_dropped_bytes
        self._flush()

    def _dispatch(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        self.stats.handled += 1
        if kind == "sample":
            self.runtime.handle(item[1], item[2])
        elif kind == "peer":  # a neighbour's gossip: it may have left range while queued
            counters = self.runtime.counters
            before = counters["dropped:out_of_range"]
            self.runtime.handle(item[1], item[2])
            if counters["dropped:out_of_range"] != before:
                counters["out_of_range_in_flight"] += 1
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
            # Listen: the follower thread has subscribed to those neighbours already.

    def _on_reply(self, tag: str, _key: str, payload: bytes) -> None:
        self._offer(("reply", tag, payload))
