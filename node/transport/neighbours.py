"""Neighbour-only delivery: one node's per-peer subscribers, declared and undeclared as its
neighbours change.

The runtime says whom it hears (``node.runtime.Listen``: the peers of the latest proximity
graph); its driver hands that set to ``NeighbourSubscriptions.update``, which subscribes to the
gossip keys of each peer that came into range (``NodeRuntime.peer_subscriptions``) and
undeclares those of each peer that left. The transport then never delivers an out-of-range
peer's gossip to the node: over Zenoh the router stops routing it to the session, on the
``MemoryBus`` the bus stops queueing it. The runtime's own range check stays as a second line.

``update`` runs on the driver's runtime loop (never in a transport callback). Counters:
``declared`` and ``undeclared`` subscribers, ``changes`` of the set.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from node.transport.base import SampleHandler, Subscription, Transport


class NeighbourSubscriptions:
    """The gossip subscribers of one node, one group per neighbour (``keys_of(peer)``)."""

    def __init__(
        self,
        transport: Transport,
        keys_of: Callable[[int], Iterable[str]],
        on_sample: SampleHandler,
    ) -> None:
        self._transport = transport
        self._keys_of = keys_of
        self._on_sample = on_sample
        self._subscriptions: dict[int, list[Subscription]] = {}
        self.peers: frozenset[int] = frozenset()
        self.declared = 0
        self.undeclared = 0
        self.changes = 0

    def update(self, peers: frozenset[int]) -> None:
        """Hear exactly ``peers`` from now on: undeclare the peers that left, then declare the
        peers that came, in id order (a deterministic order of subscription on the bus)."""
        if peers == self.peers:
            return
        self.changes += 1
        for peer in sorted(self.peers - peers):
            for subscription in self._subscriptions.pop(peer, ()):
                subscription.undeclare()
                self.undeclared += 1
        for peer in sorted(peers - self.peers):
            self._subscriptions[peer] = [
                self._transport.subscribe(key, self._on_sample) for key in self._keys_of(peer)
            ]
            self.declared += len(self._subscriptions[peer])
        self.peers = peers

    def close(self) -> None:
        """Undeclare every subscriber."""
        self.update(frozenset())

    def stats(self) -> dict[str, int]:
        """The counters, for the node's status."""
        return {
            "neighbour_subscribers_declared": self.declared,
            "neighbour_subscribers_undeclared": self.undeclared,
            "neighbour_changes": self.changes,
        }
