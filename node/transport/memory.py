"""An in-process bus on a simulated clock: the same node code as over Zenoh, in one thread.

Delivery is FIFO and deterministic: a publication is queued for every subscriber matching its
key when it is published, in the order of the endpoints' creation (then of their subscriptions),
and delivered unless that subscriber was undeclared meanwhile (like a Zenoh subscriber: nothing
reaches it once ``undeclare`` returned; ``unsubscribed`` counts what was lost so). Concrete key
expressions are indexed by key and the route of each key is cached, so a publication costs its
matching subscribers, not every subscriber of the bus. A request is answered by the
queryable's handler and its replies are queued back to the requester like publications.
Nothing here reads a clock or starts a thread, so a seeded in-process run is bit-reproducible.

Key expressions follow Zenoh: ``*`` matches one chunk, ``**`` any number of chunks.

Faults: an endpoint may belong to a robot (``endpoint(robot)``). A ``link`` policy, when set, is
asked for every delivery between two different robots' endpoints (publications, queries and
their replies; never the simulator's, a recorder's or a tap's): it drops the delivery or holds
it for a delay in simulated seconds, released by ``advance(t)`` (the driver's clock). A closed
endpoint (a killed node) receives nothing more, not even what was queued for it.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache, partial

from node.transport.base import QueryHandler, ReplyHandler, SampleHandler

LinkPolicy = Callable[[int, int, str], float | None]
"""``(source robot, destination robot, key) -> delay``: ``None`` drops the delivery, ``0.0``
delivers it now, ``d > 0`` holds it until the bus clock reaches ``now + d`` (simulated s)."""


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


def _is_concrete(key_expr: str) -> bool:
    return "*" not in key_expr


class MemorySubscription:
    """One subscriber of a ``MemoryBus`` (``node.transport.base.Subscription``)."""

    __slots__ = ("_bus", "active", "endpoint", "expr", "handler", "order")

    def __init__(
        self,
        bus: MemoryBus,
        expr: str,
        handler: SampleHandler,
        endpoint: MemoryTransport,
        order: tuple[int, int],
    ) -> None:
        self._bus, self.expr, self.handler, self.endpoint = bus, expr, handler, endpoint
        self.order = order
        self.active = True

    def deliver(self, key: str, payload: bytes) -> None:
        """Run the handler unless this subscriber was undeclared since the publication."""
        if self.active:
            self.handler(key, payload)
        else:
            self._bus.unsubscribed += 1

    def undeclare(self) -> None:
        """Stop deliveries, including those already queued (idempotent)."""
        if self.active:
            self.active = False
            self._bus._remove(self)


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

    def __init__(
        self,
        drop: Callable[[str, bytes], bool] | None = None,
        link: LinkPolicy | None = None,
    ) -> None:
        self._exact: dict[str, list[MemorySubscription]] = {}
        self._wild: list[MemorySubscription] = []
        self._queryables: list[tuple[str, QueryHandler, MemoryTransport]] = []
        self._query_routes: dict[str, list[tuple[QueryHandler, MemoryTransport]]] = {}
        self._endpoints = 0
        self._subscriptions = 0
        self.unsubscribed = 0
        """Queued deliveries lost because their subscriber was undeclared before their turn."""
        self._queue: deque[Callable[[], None]] = deque()
        self._drop = drop
        self.link = link
        self.now = 0.0
        self.delivered = 0
        self.faulted = 0
        """Deliveries the link policy dropped."""
        self._held: list[tuple[float, int, MemoryTransport | None, Callable[[], None]]] = []
        self._held_seq = 0
        self._routes: dict[str, list[MemorySubscription]] = {}

    def endpoint(self, robot: int | None = None) -> MemoryTransport:
        """A new participant (``robot``: the node it carries, for the link policy)."""
        self._endpoints += 1
        return MemoryTransport(self, robot, self._endpoints)

    def _add(self, sub: MemorySubscription) -> None:
        if _is_concrete(sub.expr):
            self._exact.setdefault(sub.expr, []).append(sub)
            self._routes.pop(sub.expr, None)
        else:
            self._wild.append(sub)
            self._routes.clear()

    def _remove(self, sub: MemorySubscription) -> None:
        if _is_concrete(sub.expr):
            subs = self._exact.get(sub.expr, [])
            if sub in subs:
                subs.remove(sub)
            if not subs:
                self._exact.pop(sub.expr, None)
            self._routes.pop(sub.expr, None)
        else:
            if sub in self._wild:
                self._wild.remove(sub)
            self._routes.clear()

    def subscriber_count(self) -> int:
        """Subscribers declared now (a measure of what a publication may cost)."""
        return len(self._wild) + sum(len(subs) for subs in self._exact.values())

    def _route(self, key: str) -> list[MemorySubscription]:
        route = self._routes.get(key)
        if route is None:
            route = [
                *self._exact.get(key, ()),
                *(s for s in self._wild if key_matches(s.expr, key)),
            ]
            route.sort(key=_order)
            self._routes[key] = route
        return route

    def _publish(self, source: MemoryTransport, key: str, payload: bytes) -> None:
        if self._drop is not None and self._drop(key, payload):
            return
        route = self._route(key)
        if self.link is None or source.robot is None:
            # One queue item runs the whole route in order: the same order as one item per
            # subscriber, since whatever a handler publishes is queued behind the route.
            if route:
                self._queue.append(partial(_fan_out, route, key, payload))
            return
        for sub in route:
            self._send(
                self._delay(source, sub.endpoint, key),
                sub.endpoint,
                partial(sub.deliver, key, payload),
            )

    def _delay(self, source: MemoryTransport, dest: MemoryTransport, key: str) -> float | None:
        """The link policy's verdict for one delivery (0 between non-robot endpoints)."""
        if self.link is None or source.robot is None or dest.robot is None:
            return 0.0
        if source.robot == dest.robot:
            return 0.0
        return self.link(source.robot, dest.robot, key)

    def _send(
        self, delay: float | None, dest: MemoryTransport | None, item: Callable[[], None]
    ) -> None:
        if delay is None:
            self.faulted += 1
        elif delay <= 0:
            self._queue.append(item)
        else:
            self._held_seq += 1
            heapq.heappush(self._held, (self.now + delay, self._held_seq, dest, item))

    def _request(
        self,
        source: MemoryTransport,
        key: str,
        payload: bytes,
        on_reply: ReplyHandler,
        on_done: Callable[[], None] | None,
    ) -> None:
        targets = self._query_routes.get(key)
        if targets is None:
            targets = [(h, ep) for expr, h, ep in self._queryables if key_matches(expr, key)]
            self._query_routes[key] = targets
        remaining = [len(targets)]

        def answered(back: float | None, replies: list[bytes]) -> None:
            for reply in replies:
                self._send(back, source, partial(on_reply, key, reply))
            remaining[0] -= 1
            if remaining[0] == 0 and on_done is not None:
                self._send(back or 0.0, source, on_done)  # like a timeout when replies are lost

        def ask(handler: QueryHandler, target: MemoryTransport) -> None:
            if target.closed:
                answered(None, [])
                return
            query = _MemoryQuery(key, payload)
            handler(query)
            answered(self._delay(target, source, key), query.replies)

        if not targets:
            if on_done is not None:
                self._queue.append(on_done)
            return
        for handler, target in targets:
            there = self._delay(source, target, key)
            if there is None:
                self.faulted += 1
                answered(None, [])
            else:
                self._send(there, None, partial(ask, handler, target))

    def advance(self, t: float) -> None:
        """Set the bus clock to ``t`` (simulated s); queue the held deliveries now due."""
        self.now = max(self.now, t)
        held = self._held
        while held and held[0][0] <= self.now + 1e-9:
            _, _, dest, item = heapq.heappop(held)
            if dest is None or not dest.closed:
                self._queue.append(item)

    def pending(self) -> int:
        """Queued items waiting (a publication to its whole route is one; not counting those
        held for a delay)."""
        return len(self._queue)

    def held(self) -> int:
        """Deliveries held for a delay."""
        return len(self._held)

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

    def __init__(self, bus: MemoryBus, robot: int | None = None, number: int = 0) -> None:
        self._bus = bus
        self.robot = robot
        self.number = number
        """Creation order on the bus (the delivery order of endpoints)."""
        self.closed = False
        self._subscriptions: list[MemorySubscription] = []

    def publish(self, key: str, payload: bytes) -> None:
        """Queue ``payload`` for every subscriber matching ``key``."""
        if not self.closed:
            self._bus._publish(self, key, payload)

    def subscribe(self, key_expr: str, on_sample: SampleHandler) -> MemorySubscription:
        """Register ``on_sample`` for ``key_expr`` until the subscription is undeclared."""
        bus = self._bus
        bus._subscriptions += 1
        sub = MemorySubscription(bus, key_expr, on_sample, self, (self.number, bus._subscriptions))
        self._subscriptions = [s for s in self._subscriptions if s.active]
        self._subscriptions.append(sub)
        if not self.closed:
            bus._add(sub)
        else:
            sub.active = False
        return sub

    def serve(self, key_expr: str, on_query: QueryHandler) -> None:
        """Register a queryable."""
        self._bus._queryables.append((key_expr, on_query, self))
        self._bus._query_routes.clear()

    def request(
        self,
        key: str,
        payload: bytes,
        on_reply: ReplyHandler,
        on_done: Callable[[], None] | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        """Queue a query; replies and ``on_done`` are delivered through the bus."""
        if not self.closed:
            self._bus._request(self, key, payload, on_reply, on_done)

    def close(self) -> None:
        """Leave the bus: our subscriptions and queryables go, and with them every delivery
        queued or held for us."""
        bus = self._bus
        for sub in self._subscriptions:
            sub.undeclare()
        self._subscriptions = []
        bus._queryables = [q for q in bus._queryables if q[2] is not self]
        bus._query_routes.clear()
        self.closed = True


def _order(sub: MemorySubscription) -> tuple[int, int]:
    return sub.order


def _fan_out(route: list[MemorySubscription], key: str, payload: bytes) -> None:
    for sub in route:
        sub.deliver(key, payload)
