"""The transport interface shared by the Zenoh adapter and the in-memory bus.

Callbacks (``on_sample``, ``on_query``, ``on_reply``) run on the transport's own threads (Zenoh)
or inside the bus's delivery loop (memory). They must never block and never call back into the
transport: they hand the bytes to the node runtime's inbox and return.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

SampleHandler = Callable[[str, bytes], None]
"""``(key, payload)`` of a received publication."""

ReplyHandler = Callable[[str, bytes], None]
"""``(key, payload)`` of one reply to a request."""


class IncomingQuery(Protocol):
    """A query received by a queryable; reply from any thread, then ``finish``."""

    @property
    def key(self) -> str:
        """The queried key."""
        ...

    @property
    def payload(self) -> bytes:
        """The query's payload (may be empty)."""
        ...

    def reply(self, payload: bytes) -> None:
        """Send one reply."""
        ...

    def finish(self) -> None:
        """Signal that no more replies follow (releases the query)."""
        ...


QueryHandler = Callable[[IncomingQuery], None]


class Subscription(Protocol):
    """A declared subscriber: ``undeclare`` stops its deliveries (idempotent)."""

    def undeclare(self) -> None:
        """No publication reaches this subscriber's handler once this returns."""
        ...


class Transport(Protocol):
    """Publish/subscribe plus queryables, the subset of Zenoh the node uses."""

    def publish(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key``."""
        ...

    def subscribe(self, key_expr: str, on_sample: SampleHandler) -> Subscription:
        """Call ``on_sample(key, payload)`` for every publication matching ``key_expr`` until
        the returned subscription is undeclared (or the transport closed)."""
        ...

    def serve(self, key_expr: str, on_query: QueryHandler) -> None:
        """Declare a queryable on ``key_expr``."""
        ...

    def request(
        self,
        key: str,
        payload: bytes,
        on_reply: ReplyHandler,
        on_done: Callable[[], None] | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        """Query ``key``; ``on_reply`` per reply, then ``on_done`` once (also on timeout)."""
        ...

    def close(self) -> None:
        """Undeclare everything and close the session."""
        ...
