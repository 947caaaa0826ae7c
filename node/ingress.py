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

MAX_HELD = 50_000
"""Deliveries held at most; beyond that the newest is dropped (and counted by the runtime)."""


@dataclass
class HeldDeliveries:
    """FIFO of ``(release time, delivery)``; a delivery is any tuple the runtime gives back to
    its own handlers (``("sample", source, topic, payload)``, ``("reply", tag, payload)``,
    ``("done", tag)``)."""

    queue: deque[tuple[float, tuple[Any, ...]]] = field(default_factory=deque)
    last_release: float = 0.0

    def __len__(self) -> int:
        return len(self.queue)

    def hold(self, now: float, delay_s: float, delivery: tuple[Any, ...]) -> bool:
        """Hold ``delivery`` until ``now + delay_s`` (or the last release, if later); ``False``
        when ``MAX_HELD`` deliveries are already held."""
        if len(self.queue) >= MAX_HELD:
            return False
        self.last_release = max(now + delay_s, self.last_release)
        self.queue.append((self.last_release, delivery))
        return True

    def due(self, now: float) -> list[tuple[Any, ...]]:
        """Remove and return, in arrival order, the deliveries whose release time is ``<= now``."""
        out = []
        queue = self.queue
        while queue and queue[0][0] <= now:
            out.append(queue.popleft()[1])
        return out
