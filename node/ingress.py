"""Deliveries held back by the ``delay`` fault before the runtime handles them.

In a process swarm nothing between two node processes can hold a message for a simulated
time, so the delay is applied where a message arrives: the simulator puts the ``delay_s`` in
force into every proximity graph (``node.messages.ProximityGraph``), and each runtime holds the
node-to-node publications and sync replies it receives for that long in simulated time before
handling them. Release times never decrease (``max(now + delay, last release)``): a delivery
never overtakes an earlier one, so a sync reply stream still ends after its replies, and
lifting the delay lets what is held drain in order. Pure: the runtime's clock drives it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

MAX_HELD = 20_000
"""Deliveries held at most; beyond that the newest is dropped (and counted by the runtime)."""
MAX_HELD_BYTES = 64 << 20
"""Payload bytes held at most (64 MiB), with the same rule."""


def _size(delivery: tuple[Any, ...]) -> int:
    return sum(len(part) for part in delivery if isinstance(part, (bytes, bytearray)))


@dataclass
class HeldDeliveries:
    """FIFO of ``(arrival time, delivery)``; a delivery is any tuple the runtime gives back to
    its own handlers (``("sample", source, topic, payload)``, ``("reply", tag, payload)``,
    ``("done", tag)``)."""

    queue: deque[tuple[float, tuple[Any, ...]]] = field(default_factory=deque)
    held_bytes: int = 0
    last_arrival: float = 0.0

    def __len__(self) -> int:
        return len(self.queue)

    def hold(self, now: float, delivery: tuple[Any, ...]) -> bool:
        """Hold ``delivery``, arrived at ``now``; ``False`` when ``MAX_HELD`` deliveries or
        ``MAX_HELD_BYTES`` are already held."""
        size = _size(delivery)
        if len(self.queue) >= MAX_HELD or self.held_bytes + size > MAX_HELD_BYTES:
            return False
        self.last_arrival = max(now, self.last_arrival)  # arrival order is release order
        self.queue.append((self.last_arrival, delivery))
        self.held_bytes += size
        return True

    def due(self, now: float, delay_s: float) -> list[tuple[Any, ...]]:
        """Remove and return, in arrival order, the deliveries that arrived ``delay_s`` (the
        delay in force now) or more before ``now``."""
        out = []
        queue = self.queue
        while queue and queue[0][0] + delay_s <= now:
            delivery = queue.popleft()[1]
            self.held_bytes -= _size(delivery)
            out.append(delivery)
        return out
