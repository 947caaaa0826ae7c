"""What the runtime asks its driver to do: the ``Action`` values ``NodeRuntime.drain`` returns.

The driver (``node.service`` over Zenoh, ``bftslam.inprocess`` on the in-memory bus) executes
them in order: ``Publish`` puts bytes on a key, ``Request`` queries a key and feeds each reply
back through ``NodeRuntime.handle_reply(tag, payload)``, then ``handle_reply_done(tag)``, and
``Listen`` sets whose gossip reaches the node (``node.transport.neighbours``: the subscribers of
``NodeRuntime.peer_subscriptions(peer)`` for exactly those peers).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Publish:
    """Publish ``payload`` on ``key``."""

    key: str
    payload: bytes


@dataclass(frozen=True, slots=True)
class Request:
    """Query ``key`` with ``payload``; replies come back through ``handle_reply(tag, ...)``."""

    key: str
    payload: bytes
    tag: str


@dataclass(frozen=True, slots=True)
class Listen:
    """Receive the gossip of exactly ``peers`` from now on (our neighbours in the latest
    proximity graph): subscribe to the peers that came into range, undeclare those that left."""

    peers: frozenset[int]


Action = Publish | Request | Listen
