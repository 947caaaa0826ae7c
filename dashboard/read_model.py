"""The dashboard's read model: the latest view of a swarm, built from its messages.

``ReadModel.ingest(key, payload)`` takes the raw publications of the swarm's key space (the keys
of ``node.keys``); ``ReadModel.ingest_record(key, record)`` takes the JSON records of a recording
(``runfiles.recording.read_run``); ``ReadModel.from_mcap(path)`` replays a whole recording. Each
message goes through three rooms:

- ``dashboard.inputs``: the edge. Bytes or a recorded dict become one typed input (a
  ``NodeStatus``, a ``BlockInput``, a sensor message, ...); blocks are verified against the
  genesis when the model has one (``genesis=``).
- ``dashboard.ingest``: ``SwarmState`` folds the input into the kept state (what is kept, and
  its bounds, are listed there).
- ``dashboard.chains``: the chain logic the accessors use (a node's blocks from its canonical
  tail or from gossip, sync targets, locators).

Nothing here raises on bad input: a message that cannot be used is dropped and counted by
reason (``drops()``). One lock guards every mutation; the documents returned by the accessors
are never mutated after they are stored (new messages replace them), so callers may read them
from any thread but must not modify them.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from dashboard import chains
from dashboard.canonical import BrokenReply, CanonicalChain
from dashboard.documents import BlockDoc
from dashboard.forks import Fork
from dashboard.ingest import SwarmState
from dashboard.inputs import Drop, Trust, normalise
from dashboard.node_views import (
    BlockSlice,
    NodeSnapshot,
    Pose,
    Position,
    SyncTarget,
    TxRecord,
)
from node.documents import RunInfo
from node.genesis import Genesis
from node.keys import ROOT, Keys
from node.messages import ProximityGraph
from node.wire import MAX_LOCATOR

__all__ = [
    "BlockSlice",
    "NodeSnapshot",
    "Position",
    "ReadModel",
    "SyncTarget",
    "TxRecord",
]

log = logging.getLogger("bftslam.dashboard")


class ReadModel:
    """Thread-safe latest view of one swarm; see the module docstring.

    ``swarm=None`` adopts the swarm of the first ``bftslam/<swarm>/...`` key ingested.
    ``clock`` gives the wall time of live messages (seconds since the epoch). ``genesis``: the
    swarm's genesis, against which blocks, heads and statuses are checked and to whose robots
    the kept state is limited (``dashboard.ingest``).
    """

    def __init__(
        self,
        swarm: str | None = None,
        clock: Callable[[], float] = time.time,
        genesis: Genesis | None = None,
    ) -> None:
        if swarm is None and genesis is not None:
            swarm = genesis.swarm
        self._keys = Keys(swarm) if swarm is not None else None
        self._clock = clock
        self._lock = threading.RLock()
        self._trust = Trust(genesis) if genesis is not None else None
        self._state = SwarmState(self._trust)
        self._nodes = self._state.nodes
        self._drops: Counter[str] = Counter()
        self._messages = 0
        self._sync_counts: Counter[str] = Counter()

    @property
    def trust(self) -> Trust | None:
        """What messages are verified against (``None``: nothing is)."""
        return self._trust

    # -- feeding --------------------------------------------------------------------------------

    @classmethod
    def from_mcap(
        cls, path: str | Path, swarm: str | None = None, genesis: Genesis | None = None
    ) -> ReadModel:
        """Replay a recording (``runfiles.recording.read_run``); raises ``OSError``/``ValueError``
        when the file cannot be read or is not MCAP (bad records inside are counted drops)."""
        from runfiles.recording import read_run

        model = cls(swarm, genesis=genesis)
        model.ingest_records((topic, t_ns / 1e9, rec) for topic, t_ns, rec in read_run(path))
        return model

    def ingest_records(self, records: Iterable[tuple[str, float, dict[str, Any]]]) -> None:
        """``ingest_record`` of each ``(key, wall seconds, record)``."""
        for key, wall, record in records:
            self.ingest_record(key, record, wall)

    def ingest(self, key: str, payload: bytes, wall: float | None = None) -> None:
        """One live publication (raw payload). Never raises."""
        self._feed(key, payload, None, wall)

    def ingest_record(self, key: str, record: dict[str, Any], wall: float | None = None) -> None:
        """One recorded message (the recorder's JSON record). Never raises."""
        self._feed(key, None, record, wall)

    def count_drop(self, reason: str) -> None:
        """Count a message dropped before it reached the model (e.g. a full queue)."""
        with self._lock:
            self._drops[reason] += 1

    def count_sync(self, name: str, n: int = 1) -> None:
        """Count a chain-sync event (``dashboard.chain_sync``: requests, replies, blocks...)."""
        with self._lock:
            self._sync_counts[name] += n

    def sync_counts(self) -> dict[str, int]:
        """Chain-sync counters by name."""
        with self._lock:
            return dict(sorted(self._sync_counts.items()))

    def _feed(
        self, key: str, payload: bytes | None, record: dict[str, Any] | None, wall: float | None
    ) -> None:
        try:
            with self._lock:
                self._messages += 1
                robot, topic = self._parse_key(key)
                value = normalise(robot, topic, payload, record, self._trust)
                self._state.apply(robot, topic, value, self._clock() if wall is None else wall)
        except Drop as exc:
            with self._lock:
                self._drops[exc.reason] += 1
        except Exception as exc:  # never let a message take the dashboard down
            with self._lock:
                self._drops[f"internal:{type(exc).__name__}"] += 1
            log.debug("dashboard dropped a message on %s", key, exc_info=True)

    def _parse_key(self, key: str) -> tuple[int | None, str]:
        if not isinstance(key, str):
            raise Drop("bad_key")
        if self._keys is None:
            parts = key.split("/")
            if len(parts) < 3 or parts[0] != ROOT:
                raise Drop("foreign_key")
            try:
                self._keys = Keys(parts[1])
            except ValueError:
                raise Drop("foreign_key") from None
        parsed = self._keys.parse(key)
        if parsed is None:
            raise Drop("foreign_key")
        return parsed

    # -- reading --------------------------------------------------------------------------------

    @property
    def swarm(self) -> str | None:
        """The swarm id (``None`` until the first key when not given)."""
        with self._lock:
            return self._keys.swarm if self._keys is not None else None

    @property
    def messages(self) -> int:
        """Messages ingested (including dropped ones)."""
        with self._lock:
            return self._messages

    def drops(self) -> dict[str, int]:
        """Dropped messages by reason."""
        with self._lock:
            return dict(sorted(self._drops.items()))

    @property
    def sim_t(self) -> float | None:
        """The latest simulated time seen on ``clock``."""
        with self._lock:
            return self._state.sim_t

    def node_ids(self) -> list[int]:
        """Robots heard of on any robot topic, sorted."""
        with self._lock:
            return sorted(self._nodes)

    def node(self, robot: int) -> NodeSnapshot | None:
        """What is known about ``robot`` (``None`` when never heard of)."""
        with self._lock:
            view = self._nodes.get(robot)
            return None if view is None else NodeSnapshot.of(robot, view)

    def nodes(self) -> list[NodeSnapshot]:
        """``node`` of every known robot, sorted by id."""
        with self._lock:
            return [NodeSnapshot.of(r, self._nodes[r]) for r in sorted(self._nodes)]

    def blocks(self, robot: int, from_height: int = 0, limit: int = 50) -> BlockSlice:
        """``robot``'s blocks with height >= ``from_height``, ascending, at most ``limit``: its
        fetched canonical tail, else its chain as gossip shows it (``dashboard.chains``)."""
        with self._lock:
            view = self._nodes.get(robot)
            if view is None:
                return BlockSlice("gossip", [])
            return chains.blocks(self._nodes, view, from_height, limit)

    def block(
        self, robot: int, height: int | None = None, hash_: str | None = None
    ) -> BlockDoc | None:
        """One of ``robot``'s blocks (as ``blocks`` serves them) by height or hash (hex), ``None``
        when not kept."""
        with self._lock:
            view = self._nodes.get(robot)
            return None if view is None else chains.block(self._nodes, view, height, hash_)

    def transaction(self, robot: int, tx_id: str) -> TxRecord | None:
        """A transaction in ``robot``'s blocks (as ``blocks`` serves them), else in its gossip;
        ``None`` if unknown."""
        with self._lock:
            view = self._nodes.get(robot)
            return None if view is None else chains.transaction(self._nodes, view, tx_id.lower())

    # -- canonical chains (fed by dashboard.chain_sync) -------------------------------------------

    def sync_targets(self) -> list[SyncTarget]:
        """Every node that announced its chain id, with its latest head (by id)."""
        with self._lock:
            targets = (chains.sync_target(r, self._nodes[r]) for r in sorted(self._nodes))
            return [t for t in targets if t is not None]

    def chain_locator(self, robot: int, max_hashes: int = MAX_LOCATOR) -> tuple[bytes, ...]:
        """The block locator to ask ``robot``'s ``chain`` queryable with (``chains``)."""
        with self._lock:
            view = self._nodes.get(robot)
            return () if view is None else chains.chain_locator(self._nodes, view, max_hashes)

    def merge_chain(self, robot: int, blocks: list[BlockDoc]) -> int:
        """Fold one ``SyncReply`` of ``robot``'s ``chain`` queryable into its canonical tail;
        return how many blocks were new (a broken reply is a counted drop, 0)."""
        with self._lock:
            try:
                view = self._state.view(robot)
            except Drop as exc:
                self._drops[f"chain:{exc.reason}"] += 1
                return 0
            if view.chain is None:
                view.chain = CanonicalChain()
            try:
                return view.chain.merge(blocks)
            except BrokenReply:
                self._drops["chain:broken_reply"] += 1
                return 0

    def proximity(self) -> ProximityGraph | None:
        """The latest proximity graph."""
        with self._lock:
            return self._state.proximity

    def positions(self) -> dict[int, Position]:
        """Latest true pose per robot."""
        with self._lock:
            return dict(self._state.positions)

    def ground_truth_keyframes(self) -> dict[int, dict[int, Pose]]:
        """True pose of every keyframe seen, per robot (copies)."""
        with self._lock:
            return {r: dict(kfs) for r, kfs in self._state.gt_keyframes.items()}

    def run(self) -> RunInfo | None:
        """The run metadata, when published."""
        with self._lock:
            return self._state.run

    def byzantine(self) -> frozenset[int]:
        """Byzantine robots per the run metadata; without it, the nodes whose own status names
        an attack."""
        with self._lock:
            if self._state.run is not None:
                return frozenset(self._state.run.byzantine)
            return frozenset(
                r for r, v in self._nodes.items() if v.status is not None and v.status.attack
            )

    def forks(self, limit: int = 20) -> tuple[int, list[Fork]]:
        """How many heights had more than one block on gossip, and the ``limit`` highest."""
        with self._lock:
            return self._state.forks.count, self._state.forks.forks(limit)

    def scenes(self) -> dict[str, list[tuple[int, int]]]:
        """Per scene, the ``(robot, keyframe)`` pairs seen to observe it (copies)."""
        with self._lock:
            return {name: list(seen) for name, seen in sorted(self._state.scenes.items())}
