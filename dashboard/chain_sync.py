"""Fetch each node's canonical chain through its ``robot/<id>/chain`` queryable.

The same block-locator sync the nodes use among themselves (``node.wire.SyncRequest`` /
``SyncReply``, answered by ``node.runtime.NodeRuntime.handle_query``). ``ChainSync`` only decides
and decodes; ``dashboard.service.LiveFeed`` sends the requests and hands the replies back on its
feeder thread::

    for request in sync.due(now):                   # on head change, at most one per node
        transport.request(request.key, request.payload, on_reply, on_done)
    sync.on_reply(robot, payload)                   # decode, merge into the read model
    sync.on_done(robot, now)                        # reply stream over: schedule the next one

A node is asked only when its latest announced head (``robot/<id>/head`` or its status) is not in
the canonical tail the read model keeps, with at most one request in flight per node and at most
one started per ``min_interval_s`` (a full reply is followed at once: more blocks wait); a
request that brought nothing new backs off (doubling, up to ``max_backoff_s``). A reply holds at
most ``MAX_SYNC_BLOCKS`` blocks, so catching up on a long chain takes a few rounds (the first
locator starts near the head, see ``ReadModel.chain_locator``). The request names the queried
node itself as the requester: a node's queryable answers itself whatever its proximity filter
says, and the dashboard is not a robot.

Not thread-safe: call it from one thread (the feeder).
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass

from pydantic import ValidationError

from dashboard.documents import BlockDoc
from dashboard.inputs import Drop
from dashboard.read_model import ReadModel
from node.errors import DecodeError
from node.keys import Keys
from node.wire import MAX_SYNC_BLOCKS, SyncRequest, block_to_json, decode_sync_reply

log = logging.getLogger("bftslam.dashboard")

MIN_INTERVAL_S = 0.5
"""Shortest time between two requests to one node (unless the last one made progress)."""
MAX_BACKOFF_S = 8.0
REQUEST_TIMEOUT_S = 3.0
MAX_REPLY_TXS = 4096
"""Per-block transaction limit when decoding replies (above any genesis' ``max_block_txs``)."""
MAX_REPLY_TX_BYTES = 1 << 16


@dataclass(frozen=True, slots=True)
class ChainRequest:
    """One query to send: ``payload`` (a ``SyncRequest``) on ``key`` for ``robot``."""

    robot: int
    key: str
    payload: bytes


@dataclass
class _NodeSync:
    in_flight_since: float | None = None
    progressed: bool = False
    full_reply: bool = False
    next_at: float = 0.0
    backoff_s: float = MIN_INTERVAL_S


class ChainSync:
    """Keeps ``model``'s canonical tails up to date; see the module docstring."""

    def __init__(
        self,
        model: ReadModel,
        keys: Keys,
        min_interval_s: float = MIN_INTERVAL_S,
        max_backoff_s: float = MAX_BACKOFF_S,
        timeout_s: float = REQUEST_TIMEOUT_S,
    ) -> None:
        self._model = model
        self._keys = keys
        self.min_interval_s = min_interval_s
        self.max_backoff_s = max_backoff_s
        self.timeout_s = timeout_s
        self._nodes: dict[int, _NodeSync] = {}

    @property
    def stats(self) -> Counter[str]:
        """``requests``, ``replies``, ``blocks`` (new), ``bad_replies``, ``expired`` (kept in the
        read model: ``ReadModel.sync_counts``, shown by ``/healthz``)."""
        return Counter(self._model.sync_counts())

    def due(self, now: float) -> list[ChainRequest]:
        """The requests to send now (each marks its node in flight)."""
        out = []
        for target in self._model.sync_targets():
            if target.head_known:
                continue
            node = self._nodes.get(target.robot)
            if node is None:
                node = self._nodes[target.robot] = _NodeSync(backoff_s=self.min_interval_s)
            if node.in_flight_since is not None:
                if now - node.in_flight_since < 2 * self.timeout_s:
                    continue
                self._model.count_sync("expired")  # its on_done was lost (e.g. a full queue)
                self._finish(node, now)
            if now < node.next_at:
                continue
            request = SyncRequest(
                target.chain_id,
                target.robot,
                self._model.chain_locator(target.robot),
                MAX_SYNC_BLOCKS,
            )
            node.in_flight_since = now
            node.progressed = False
            node.full_reply = False
            self._model.count_sync("requests")
            out.append(
                ChainRequest(
                    target.robot, self._keys.robot(target.robot, "chain"), request.encode()
                )
            )
        return out

    def on_reply(self, robot: int, payload: bytes) -> None:
        """One reply of ``robot``'s queryable: decode it and merge it into the read model."""
        self._model.count_sync("replies")
        trust = self._model.trust
        try:
            blocks = decode_sync_reply(payload, MAX_REPLY_TXS, MAX_REPLY_TX_BYTES)
            if trust is not None:
                for b in blocks:
                    trust.verify(b)  # chain id, signer, signature: never merge a forged block
            docs = [BlockDoc.model_validate(block_to_json(b)) for b in blocks]
        except Drop as exc:
            self._model.count_sync("bad_replies")
            self._model.count_drop(f"chain:{exc.reason}")
            return
        except (DecodeError, ValidationError) as exc:
            self._model.count_sync("bad_replies")
            self._model.count_drop("chain:bad_reply")
            log.debug("bad sync reply from node %d: %s", robot, exc)
            return
        new = self._model.merge_chain(robot, docs)
        self._model.count_sync("blocks", new)
        node = self._nodes.get(robot)
        if node is not None and new:
            node.progressed = True
            node.full_reply = node.full_reply or len(docs) >= MAX_SYNC_BLOCKS

    def on_done(self, robot: int, now: float) -> None:
        """``robot``'s reply stream ended (all replies in, timeout, or no queryable)."""
        node = self._nodes.get(robot)
        if node is not None and node.in_flight_since is not None:
            self._finish(node, now)

    def _finish(self, node: _NodeSync, now: float) -> None:
        started = node.in_flight_since if node.in_flight_since is not None else now
        node.in_flight_since = None
        if node.progressed:
            node.backoff_s = self.min_interval_s
            # a full reply (MAX_SYNC_BLOCKS) means more blocks wait: ask again at once
            node.next_at = now if node.full_reply else started + self.min_interval_s
        else:
            node.next_at = now + node.backoff_s
            node.backoff_s = min(self.max_backoff_s, 2 * node.backoff_s)
