"""An in-process bus on a simulated clock: the same node code as over Zenoh, in one thread.

Delivery is FIFO and deterministic: a publication is delivered to every matching subscriber in
subscription order; a request is answered by the queryable's handler and its replies are queued
back to the requester like publications. Nothing here reads a clock or starts a thread, so a
seeded in-process run is bit-reproducible.

Key expressions follow Zenoh: ``*`` matches one chunk, ``**`` any number of chunks.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache, partial

from node.transport.base import QueryHandler, ReplyHandler, SampleHandler


@lru_cache(maxsize=4096)
def key_matches(expr: str, key: str) -> bool:
    """True when Zenoh key expression ``expr`` matches the concrete ``key``."""
    return _match(tuple(expr.split("/")), tuple(key.split("/")))


def _match(expr: tuple[str, ...], key: tuple[str, ...]) -> bool:
    if not expr:
        return not key
    head = expr[0]
    if head == "**":
        return any(_match(expr[1:], key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    if head == "*" or head == key[0]:
        return _match(expr[1:], key[1:])
    return False


@dataclass
class _MemoryQuery:
    key: str
    payload: bytes
    replies: list[bytes] = field(default_factory=list)
    done: bool = False

    def reply(self, payload: bytes) -> None:
        self.replies.append(payload)

    def finish(self) -> None:
        self.done = True


class MemoryBus:
    """The shared medium. ``endpoint()`` gives each participant its own ``Transport``."""

    def __init__(self, drop: Callable[[str, bytes], bool] | None = None) -> None:
        self._subscribers: list[tuple[str, SampleHandler]] = []
        self._queryables: list[tuple[str, QueryHandler]] = []
        self._queue: deque[Callable[[], None]] = deque()
        self._drop = drop
        self.delivered = 0
        self._routes: dict[str, list[SampleHandler]] = {}

    def endpoint(self) -> MemoryTransport:
        """A new participant."""
        return MemoryTransport(self)

    def _publish(self, key: str, payload: bytes) -> None:
        if self._drop is not None and self._drop(key, payload):
            return
        handlers = self._routes.get(key)
        if handlers is None:
            handlers = [h for expr, h in self._subscribers if key_matches(expr, key)]
            self._routes[key] = handlers
        for handler in handlers:
            self._queue.append(partial(handler, key, payload))

    def _request(
        self,
        key: str,
        payload: bytes,
        on_reply: ReplyHandler,
        on_done: Callable[[], None] | None,
    ) -> None:
        def run() -> None:
            for expr, handler in self._queryables:
                if key_matches(expr, key):
                    query = _MemoryQuery(key, payload)
                    handler(query)
                    for reply in query.replies:
                        self._queue.append(partial(on_reply, key, reply))
            if on_done is not None:
                self._queue.append(on_done)

        self._queue.append(run)

    def pending(self) -> int:
        """Deliveries waiting."""
        return len(self._queue)

    def deliver(self, limit: int = 1_000_000) -> int:
        """Run queued deliveries (including those they cause) until none is left."""
        count = 0
        while self._queue and count < limit:
            self._queue.popleft()()
            count += 1
        self.delivered += count
        return count


class MemoryTransport:
    """One participant's view of a ``MemoryBus`` (implements ``node.transport.base.Transport``)."""

    def __init__(self, bus: MemoryBus) -> None:
        self._bus = bus

    def publish(self, key: str, payload: bytes) -> None:
        """Queue ``payload`` for every subscriber matching ``key``."""
        self._bus._publish(key, payload)

    def subscribe(self, key_expr: str, on_sample: SampleHandler) -> None:
        """Register ``on_sample`` for ``key_expr``."""
        self._bus._subscribers.append((key_expr, on_sample))
        self._bus._routes.clear()

    def serve(self, key_expr: str, on_query: QueryHandler) -> None:
        """Register a queryable."""
        self._bus._queryables.append((key_expr, on_query))

    def request(
        self,
        key: str,
        payload: bytes,
        on_reply: ReplyHandler,
        on_done: Callable[[], None] | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        """Queue a query; replies and ``on_done`` are delivered through the bus."""
        self._bus._request(key, payload, on_reply, on_done)

    def close(self) -> None:
        """Nothing to release."""
