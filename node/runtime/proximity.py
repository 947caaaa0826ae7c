"""Who is in radio range, and the peer deliveries a ``delay`` fault holds back.

Inputs: each ``ProximityGraph`` (``update``: its edges and ``delay_s``) and each peer delivery
the router is about to handle (``held_back``). Outputs: ``in_range(robot)``, the peers that just
came into range (``update``'s return, for mempool sync), and the held deliveries that are due
(``due``, in arrival order; ``node.ingress``). Peer messages are processed only while the latest
graph says the peer is in range, unless ``NodeConfig.proximity_filter`` is off.

With the filter on, each change of the neighbour set is also told to the driver as a ``Listen``
action (queued before anything the change causes, such as the rendezvous sync): the transport
then delivers only the neighbours' gossip (``node.transport.neighbours``), and ``in_range`` is
the second line, for what was already in flight when a peer left.
"""

from __future__ import annotations

from typing import Any

from node.ingress import HeldDeliveries
from node.messages import ProximityGraph
from node.runtime.actions import Listen
from node.runtime.context import NodeContext


def neighbours_in(graph: ProximityGraph, robot: int) -> frozenset[int]:
    """The robots that ``graph`` puts in radio range of ``robot`` (never itself)."""
    return frozenset(b if a == robot else a for a, b in graph.edges if robot in (a, b) and a != b)


class Proximity:
    """Our neighbours and the ingress hold of one node."""

    def __init__(self, ctx: NodeContext) -> None:
        self._ctx = ctx
        self._filter = ctx.config.proximity_filter
        self.neighbours: frozenset[int] = frozenset()
        self.delay_s = 0.0  # the delay fault in force (ProximityGraph.delay_s)
        self.held = HeldDeliveries()

    def in_range(self, robot: int) -> bool:
        """True when messages of ``robot`` are to be processed now."""
        return not self._filter or robot in self.neighbours

    def update(self, graph: ProximityGraph) -> list[int]:
        """Take a new proximity graph; return the peers that came into range, sorted."""
        self.delay_s = graph.delay_s
        neighbours = neighbours_in(graph, self._ctx.robot)
        if neighbours == self.neighbours:
            return []
        arrived = neighbours - self.neighbours
        self.neighbours = neighbours
        if self._filter:
            self._ctx.outbox.append(Listen(neighbours))
            self._ctx.counters["neighbour_changes"] += 1
        return sorted(arrived)

    def held_back(self, delivery: tuple[Any, ...]) -> bool:
        """Hold ``delivery`` while a ``delay`` fault is in force or earlier deliveries wait
        (``node.ingress``); ``True`` when it was taken (held, or dropped as overflow)."""
        if not (self.delay_s > 0 or self.held):
            return False
        ctx = self._ctx
        if self.held.hold(ctx.now, delivery):
            ctx.counters["ingress_delayed"] += 1
        else:
            ctx.drop("ingress_delay_overflow")
        return True

    def due(self) -> list[tuple[Any, ...]]:
        """The held deliveries due at the context's ``now``, in arrival order (removed)."""
        return self.held.due(self._ctx.now, self.delay_s)
