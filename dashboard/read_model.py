"""The dashboard's read model: the latest view of a swarm, built from its messages.

``ReadModel.ingest(key, payload)`` takes the raw publications of the swarm's key space (the keys
of ``node.keys``); ``ReadModel.ingest_record(key, record)`` takes the JSON records of a recording
(``runfiles.recording.read_run``, where binary topics are ``node.wire.payload_to_json`` views);
``ReadModel.from_mcap(path)`` replays a whole recording. What is kept::

    robot/<id>/status     latest status per node, and the latest *full* one (loop closures)
    robot/<id>/estimate   latest estimate per node
    robot/<id>/block      the last ``MAX_BLOCKS`` blocks per publishing robot (by hash, height),
                          and every distinct block per height (``ForkLog``: forks seen)
    robot/<id>/tx         the last ``MAX_GOSSIP_TXS`` gossiped transactions per robot
    robot/<id>/head       the node's latest announced head and chain id (what to sync)
    robot/<id>/sensor     scene observations: which keyframes saw which scene
    proximity             the latest ``ProximityGraph``
    groundtruth           current true positions (``RobotStates`` / ``GroundTruth``) and the
                          true pose of every keyframe (``GroundTruth`` with ``keyframe``)
    run                   the run metadata JSON
    clock                 the swarm's simulated time

plus, per node, the simulated and wall time it was last heard of, and the tail of its canonical
chain fetched from its ``chain`` queryable (``merge_chain``, fed by ``dashboard.chain_sync``).

A node's blocks (``blocks``, ``block``, ``transaction``) come from that canonical tail when it
was fetched (source ``"chain"``); otherwise (a recording, or before the first reply) from gossip
(source ``"gossip"``): the chain found by walking parent hashes back from the head of the node's
latest status through every gossiped block, or, when that head was not gossiped, the blocks the
node itself relayed, one per height (the one seen last).

Nothing here raises on bad input: a message that cannot be used is dropped and counted by
reason (``drops()``). One lock guards every mutation; the documents returned by the accessors
are never mutated after they are stored (new messages replace them), so callers may read them
from any thread but must not modify them.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import Counter, OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ValidationError

from dashboard.canonical import MAX_CHAIN_BLOCKS, BrokenReply, CanonicalChain
from dashboard.documents import BlockDoc, TxDoc
from dashboard.forks import Fork, ForkLog
from node.block import Block
from node.documents import Estimate, NodeStatus, RunInfo
from node.errors import DecodeError
from node.keys import ROOT, Keys
from node.messages import (
    GroundTruth,
    ProximityGraph,
    RobotStates,
    SceneObservation,
    decode_message,
)
from node.transaction import Transaction
from node.wire import MAX_LOCATOR, HeadAnnouncement, block_to_json, transaction_to_json

log = logging.getLogger("bftslam.dashboard")

MAX_BLOCKS = 200
"""Blocks kept per publishing robot."""
MAX_GOSSIP_TXS = 1000
"""Gossiped (not necessarily mined) transactions kept per publishing robot."""
MAX_JSON_BYTES = 1 << 22
MAX_GT_KEYFRAMES = 100_000
"""Ground-truth keyframe poses kept per robot."""
MAX_SCENES = 1024
MAX_SCENE_OBSERVATIONS = 32
"""Keyframes kept per scene (the first ones that saw it)."""

Pose = tuple[float, float, float]
BlockSource = Literal["chain", "gossip"]
_M = TypeVar("_M", bound=BaseModel)
_D = TypeVar("_D", NodeStatus, Estimate, RunInfo)


@dataclass(frozen=True, slots=True)
class Position:
    """A robot's true pose at simulated time ``t``."""

    t: float
    x: float
    y: float
    theta: float


@dataclass(frozen=True, slots=True)
class TxRecord:
    """A transaction's JSON view and the block that holds it (``None`` when only gossiped)."""

    tx: TxDoc
    block_hash: str | None
    block_height: int | None


@dataclass(frozen=True, slots=True)
class BlockSlice:
    """A node's blocks, ascending, and where they came from (see the module docstring)."""

    source: BlockSource
    blocks: list[BlockDoc]


@dataclass(frozen=True, slots=True)
class SyncTarget:
    """What to ask a node's ``chain`` queryable: its chain id and latest announced head, and
    what we hold of its canonical chain (``tip`` hex hash, ``None``: nothing yet)."""

    robot: int
    chain_id: bytes
    head_height: int
    head_hash: str
    tip: str | None
    head_known: bool
    """True when the announced head is already in the kept canonical tail."""


@dataclass
class _NodeView:
    status: NodeStatus | None = None
    full_status: NodeStatus | None = None
    estimate: Estimate | None = None
    blocks: OrderedDict[str, BlockDoc] = field(default_factory=OrderedDict)
    by_height: dict[int, str] = field(default_factory=dict)
    tx_in_block: dict[str, str] = field(default_factory=dict)
    gossip_txs: OrderedDict[str, TxDoc] = field(default_factory=OrderedDict)
    chain: CanonicalChain | None = None
    chain_id: bytes | None = None
    latest_head: tuple[int, str] | None = None
    last_sim_t: float | None = None
    last_wall: float | None = None


@dataclass(frozen=True, slots=True)
class NodeSnapshot:
    """What the read model holds about one node (frozen documents, shared)."""

    robot: int
    status: NodeStatus | None
    full_status: NodeStatus | None
    estimate: Estimate | None
    block_count: int
    last_sim_t: float | None
    last_wall: float | None
    chain_blocks: int = 0
    """Canonical blocks fetched from the node's ``chain`` queryable and kept."""


class _Drop(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _reject_constant(name: str) -> Any:
    raise ValueError(f"non-finite number {name}")


def _json_object(payload: bytes) -> dict[str, Any]:
    if len(payload) > MAX_JSON_BYTES:
        raise _Drop("oversized")
    try:
        value = json.loads(payload.decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise _Drop("bad_json") from None
    if not isinstance(value, dict):
        raise _Drop("not_object")
    return value


def _number(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    out = float(value)
    return out if math.isfinite(out) else None


def _without_type(record: dict[str, Any]) -> dict[str, Any]:
    """A recorded ``payload_to_json`` view without its ``type`` tag."""
    return {k: v for k, v in record.items() if k != "type"}


def _document(kind: type[_D], data: object, reason: str) -> _D:
    try:
        return kind.from_json(data)
    except DecodeError:
        raise _Drop(reason) from None


def _validate(model: type[_M], data: object, reason: str) -> _M:
    try:
        return model.model_validate(data)
    except ValidationError:
        raise _Drop(reason) from None


class ReadModel:
    """Thread-safe latest view of one swarm; see the module docstring.

    ``swarm=None`` adopts the swarm of the first ``bftslam/<swarm>/...`` key ingested.
    ``clock`` gives the wall time of live messages (seconds since the epoch).
    """

    def __init__(self, swarm: str | None = None, clock: Callable[[], float] = time.time) -> None:
        self._keys = Keys(swarm) if swarm is not None else None
        self._clock = clock
        self._lock = threading.RLock()
        self._nodes: dict[int, _NodeView] = {}
        self._drops: Counter[str] = Counter()
        self._messages = 0
        self._sim_t: float | None = None
        self._proximity: ProximityGraph | None = None
        self._positions: dict[int, Position] = {}
        self._gt_keyframes: dict[int, dict[int, Pose]] = {}
        self._run: RunInfo | None = None
        self._forks = ForkLog()
        self._scenes: dict[str, list[tuple[int, int]]] = {}
        self._sync_counts: Counter[str] = Counter()

    # -- feeding --------------------------------------------------------------------------------

    @classmethod
    def from_mcap(cls, path: str | Path, swarm: str | None = None) -> ReadModel:
        """Replay a recording (``runfiles.recording.read_run``); raises ``OSError``/``ValueError``
        when the file cannot be read or is not MCAP (bad records inside are counted drops)."""
        from runfiles.recording import read_run

        model = cls(swarm)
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
                self._dispatch(key, payload, record, self._clock() if wall is None else wall)
        except _Drop as exc:
            with self._lock:
                self._drops[exc.reason] += 1
        except Exception as exc:  # never let a message take the dashboard down
            with self._lock:
                self._drops[f"internal:{type(exc).__name__}"] += 1
            log.debug("dashboard dropped a message on %s", key, exc_info=True)

    def _parse_key(self, key: str) -> tuple[int | None, str]:
        if not isinstance(key, str):
            raise _Drop("bad_key")
        if self._keys is None:
            parts = key.split("/")
            if len(parts) < 3 or parts[0] != ROOT:
                raise _Drop("foreign_key")
            try:
                self._keys = Keys(parts[1])
            except ValueError:
                raise _Drop("foreign_key") from None
        parsed = self._keys.parse(key)
        if parsed is None:
            raise _Drop("foreign_key")
        return parsed

    def _dispatch(
        self, key: str, payload: bytes | None, record: dict[str, Any] | None, wall: float
    ) -> None:
        robot, topic = self._parse_key(key)
        if record is not None:
            if not isinstance(record, dict):
                raise _Drop("not_object")
            if "undecodable" in record:
                raise _Drop(f"undecodable:{record.get('undecodable')}")
        elif not isinstance(payload, (bytes, bytearray)):
            raise _Drop("bad_payload")
        if robot is None:
            self._swarm_topic(topic, payload, record)
            return
        sim_t = self._robot_topic(robot, topic, payload, record)
        view = self._nodes.get(robot)
        if view is None:
            return
        t = sim_t if sim_t is not None else self._sim_t
        if t is not None and (view.last_sim_t is None or t >= view.last_sim_t):
            view.last_sim_t = t
        view.last_wall = wall

    def _message(self, payload: bytes | None, record: dict[str, Any] | None) -> Any:
        data = payload if payload is not None else json.dumps(record).encode()
        try:
            return decode_message(bytes(data), max_size=MAX_JSON_BYTES)
        except DecodeError:
            raise _Drop("decode_error") from None

    def _swarm_topic(
        self, topic: str, payload: bytes | None, record: dict[str, Any] | None
    ) -> None:
        if topic == "clock":
            doc = record if record is not None else _json_object(payload or b"")
            t = _number(doc.get("t"))
            if t is None:
                raise _Drop("bad_clock")
            if self._sim_t is None or t > self._sim_t:
                self._sim_t = t
        elif topic == "proximity":
            msg = self._message(payload, record)
            if not isinstance(msg, ProximityGraph):
                raise _Drop("wrong_type")
            self._proximity = msg
        elif topic == "groundtruth":
            msg = self._message(payload, record)
            if isinstance(msg, RobotStates):
                for robot, x, y, theta in msg.poses:
                    self._set_position(robot, Position(msg.t, x, y, theta))
            elif isinstance(msg, GroundTruth):
                self._set_position(msg.robot, Position(msg.t, *msg.pose))
                if msg.keyframe is not None:
                    kfs = self._gt_keyframes.setdefault(msg.robot, {})
                    if len(kfs) < MAX_GT_KEYFRAMES or msg.keyframe in kfs:
                        kfs[msg.keyframe] = msg.pose
            else:
                raise _Drop("wrong_type")
        elif topic == "run":
            doc = record if record is not None else _json_object(payload or b"")
            if doc.get("type") != "run":
                raise _Drop("wrong_type")
            self._run = _document(RunInfo, doc, "bad_run")
        # control: nothing to show

    def _set_position(self, robot: int, pos: Position) -> None:
        old = self._positions.get(robot)
        if old is None or pos.t >= old.t:
            self._positions[robot] = pos

    def _view(self, robot: int) -> _NodeView:
        view = self._nodes.get(robot)
        if view is None:
            view = self._nodes[robot] = _NodeView()
        return view

    def _robot_topic(
        self, robot: int, topic: str, payload: bytes | None, record: dict[str, Any] | None
    ) -> float | None:
        """Handle a robot topic; return the message's simulated time when it has one."""
        if topic == "status":
            status = _document(NodeStatus, self._doc(payload, record), "bad_status")
            if status.robot != robot:
                raise _Drop("robot_mismatch")
            view = self._view(robot)
            view.status = status
            view.latest_head = (status.head.height, status.head.hash)
            if status.full and status.loop_closures is not None:
                view.full_status = status
            return status.t
        if topic == "estimate":
            estimate = _document(Estimate, self._doc(payload, record), "bad_estimate")
            if estimate.robot != robot:
                raise _Drop("robot_mismatch")
            self._view(robot).estimate = estimate
            return estimate.t
        if topic == "block":
            if record is None:
                try:
                    record = block_to_json(Block.decode(bytes(payload or b"")))
                except DecodeError:
                    raise _Drop("decode_error") from None
            block = _validate(BlockDoc, _without_type(record), "bad_block")
            self._add_block(self._view(robot), block)
            self._forks.add(block.height, block.hash, block.signer)
            return None
        if topic == "tx":
            if record is None:
                try:
                    record = transaction_to_json(Transaction.decode(bytes(payload or b"")))
                except DecodeError:
                    raise _Drop("decode_error") from None
            tx = _validate(TxDoc, _without_type(record), "bad_tx")
            view = self._view(robot)
            view.gossip_txs[tx.tx_id] = tx
            view.gossip_txs.move_to_end(tx.tx_id)
            while len(view.gossip_txs) > MAX_GOSSIP_TXS:
                view.gossip_txs.popitem(last=False)
            return None
        if topic == "head":
            self._head(self._view(robot), robot, payload, record)
            return None
        if topic == "sensor":
            self._view(robot)
            msg = self._message(payload, record)
            if isinstance(msg, SceneObservation):
                self._add_scene_observation(msg)
            return None
        if topic == "posegraph":
            self._view(robot)  # the robot is alive; contents are not shown
            return None
        return None  # chain / state are queryables: nothing is published there

    @staticmethod
    def _head(
        view: _NodeView, robot: int, payload: bytes | None, record: dict[str, Any] | None
    ) -> None:
        """A head announcement: live bytes carry the chain id, a recorded JSON view does not."""
        if record is None:
            try:
                ann = HeadAnnouncement.decode(bytes(payload or b""))
            except DecodeError:
                raise _Drop("decode_error") from None
            if ann.robot != robot:
                raise _Drop("robot_mismatch")
            view.chain_id = ann.chain_id
            view.latest_head = (ann.height, ann.head_hash.hex())
            return
        height, head_hash = record.get("height"), record.get("hash")
        if record.get("robot") != robot:
            raise _Drop("robot_mismatch")
        if not isinstance(height, int) or isinstance(height, bool) or height < 0:
            raise _Drop("bad_head")
        if not isinstance(head_hash, str) or len(head_hash) != 64:
            raise _Drop("bad_head")
        view.latest_head = (height, head_hash.lower())

    def _add_scene_observation(self, obs: SceneObservation) -> None:
        seen = self._scenes.get(obs.scene)
        if seen is None:
            if len(self._scenes) >= MAX_SCENES:
                return
            seen = self._scenes[obs.scene] = []
        if len(seen) < MAX_SCENE_OBSERVATIONS and (obs.robot, obs.keyframe) not in seen:
            seen.append((obs.robot, obs.keyframe))

    @staticmethod
    def _doc(payload: bytes | None, record: dict[str, Any] | None) -> dict[str, Any]:
        return record if record is not None else _json_object(payload or b"")

    def _add_block(self, view: _NodeView, block: BlockDoc) -> None:
        h = block.hash
        if h in view.blocks:
            view.blocks.move_to_end(h)
        else:
            view.blocks[h] = block
            for tx in block.transactions:
                view.tx_in_block[tx.tx_id] = h
        view.by_height[block.height] = h
        while len(view.blocks) > MAX_BLOCKS:
            old_hash, old = view.blocks.popitem(last=False)
            for tx in old.transactions:
                if view.tx_in_block.get(tx.tx_id) == old_hash:
                    del view.tx_in_block[tx.tx_id]
            if view.by_height.get(old.height) == old_hash:
                del view.by_height[old.height]
                for other_hash, other in reversed(view.blocks.items()):
                    if other.height == old.height:
                        view.by_height[old.height] = other_hash
                        break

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
            return self._sim_t

    def node_ids(self) -> list[int]:
        """Robots heard of on any robot topic, sorted."""
        with self._lock:
            return sorted(self._nodes)

    def node(self, robot: int) -> NodeSnapshot | None:
        """What is known about ``robot`` (``None`` when never heard of)."""
        with self._lock:
            view = self._nodes.get(robot)
            if view is None:
                return None
            return NodeSnapshot(
                robot,
                view.status,
                view.full_status,
                view.estimate,
                len(view.blocks),
                view.last_sim_t,
                view.last_wall,
                len(view.chain) if view.chain is not None else 0,
            )

    def nodes(self) -> list[NodeSnapshot]:
        """``node`` of every known robot, sorted by id."""
        with self._lock:
            return [s for r in sorted(self._nodes) if (s := self.node(r)) is not None]

    def blocks(self, robot: int, from_height: int = 0, limit: int = 50) -> BlockSlice:
        """``robot``'s blocks with height >= ``from_height``, ascending, at most ``limit``: its
        fetched canonical tail, else its chain as gossip shows it (module docstring)."""
        with self._lock:
            view = self._nodes.get(robot)
            if view is None:
                return BlockSlice("gossip", [])
            if view.chain is not None and len(view.chain):
                return BlockSlice("chain", view.chain.blocks(from_height, limit))
            chain = [b for b in self._gossip_chain(view) if b.height >= from_height]
            return BlockSlice("gossip", chain[: max(limit, 0)])

    def block(
        self, robot: int, height: int | None = None, hash_: str | None = None
    ) -> BlockDoc | None:
        """One of ``robot``'s blocks (as ``blocks`` serves them) by height or hash (hex), ``None``
        when not kept."""
        with self._lock:
            view = self._nodes.get(robot)
            if view is None:
                return None
            if view.chain is not None and len(view.chain):
                if hash_ is not None:
                    return view.chain.by_hash(hash_)
                return view.chain.by_height(height) if height is not None else None
            for b in self._gossip_chain(view):
                if b.hash == hash_.lower() if hash_ is not None else b.height == height:
                    return b
            return None

    def transaction(self, robot: int, tx_id: str) -> TxRecord | None:
        """A transaction in ``robot``'s blocks (as ``blocks`` serves them), else in its gossip;
        ``None`` if unknown."""
        tx_id = tx_id.lower()
        with self._lock:
            view = self._nodes.get(robot)
            if view is None:
                return None
            if view.chain is not None and len(view.chain):
                holder = view.chain.block_of_tx(tx_id)
                candidates = [holder] if holder is not None else []
            else:
                candidates = self._gossip_chain(view)
            for block in candidates:
                for tx in block.transactions:
                    if tx.tx_id == tx_id:
                        return TxRecord(tx, block.hash, block.height)
            gossip = view.gossip_txs.get(tx_id)
            if gossip is not None:
                return TxRecord(gossip, None, None)
            return None

    def _gossiped(self, block_hash: str) -> BlockDoc | None:
        for view in self._nodes.values():
            block = view.blocks.get(block_hash)
            if block is not None:
                return block
        return None

    def _gossip_chain(self, view: _NodeView) -> list[BlockDoc]:
        """The node's chain per gossip, ascending (at most ``MAX_CHAIN_BLOCKS``)."""
        head = view.status.head.hash if view.status is not None else None
        block = self._gossiped(head) if head is not None else None
        if block is None:
            heights = sorted(view.by_height)[-MAX_CHAIN_BLOCKS:]
            return [view.blocks[view.by_height[h]] for h in heights]
        chain = [block]
        while len(chain) < MAX_CHAIN_BLOCKS and block.height > 0:
            parent = self._gossiped(block.parent_hash)
            if parent is None or parent.height != block.height - 1:
                break
            chain.append(parent)
            block = parent
        chain.reverse()
        return chain

    # -- canonical chains (fed by dashboard.chain_sync) -------------------------------------------

    def sync_targets(self) -> list[SyncTarget]:
        """Every node that announced its chain id, with its latest head (by id)."""
        with self._lock:
            out = []
            for robot in sorted(self._nodes):
                view = self._nodes[robot]
                if view.chain_id is None or view.latest_head is None:
                    continue
                height, head_hash = view.latest_head
                tip = view.chain.tip if view.chain is not None else None
                known = view.chain is not None and head_hash in view.chain
                out.append(
                    SyncTarget(
                        robot,
                        view.chain_id,
                        height,
                        head_hash,
                        tip.hash if tip is not None else None,
                        known,
                    )
                )
            return out

    def chain_locator(self, robot: int, max_hashes: int = MAX_LOCATOR) -> tuple[bytes, ...]:
        """The block locator to ask ``robot``'s ``chain`` queryable with: what we keep of its
        canonical chain (newest first), then the oldest block of its gossip chain so that a
        first fetch starts ``MAX_CHAIN_BLOCKS`` below its head rather than at genesis."""
        with self._lock:
            view = self._nodes.get(robot)
            if view is None:
                return ()
            hashes = view.chain.locator(max_hashes - 1) if view.chain is not None else []
            gossip = self._gossip_chain(view)
            if gossip and gossip[0].hash not in hashes:
                hashes.append(gossip[0].hash)
            return tuple(bytes.fromhex(h) for h in hashes[:max_hashes])

    def merge_chain(self, robot: int, blocks: list[BlockDoc]) -> int:
        """Fold one ``SyncReply`` of ``robot``'s ``chain`` queryable into its canonical tail;
        return how many blocks were new (a broken reply is a counted drop, 0)."""
        with self._lock:
            view = self._view(robot)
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
            return self._proximity

    def positions(self) -> dict[int, Position]:
        """Latest true pose per robot."""
        with self._lock:
            return dict(self._positions)

    def ground_truth_keyframes(self) -> dict[int, dict[int, Pose]]:
        """True pose of every keyframe seen, per robot (copies)."""
        with self._lock:
            return {r: dict(kfs) for r, kfs in self._gt_keyframes.items()}

    def run(self) -> RunInfo | None:
        """The run metadata, when published."""
        with self._lock:
            return self._run

    def byzantine(self) -> frozenset[int]:
        """Byzantine robots per the run metadata; without it (or without a list there), the
        nodes whose own status names an attack."""
        with self._lock:
            if self._run is not None:
                return frozenset(self._run.byzantine)
            return frozenset(
                r for r, v in self._nodes.items() if v.status is not None and v.status.attack
            )

    def forks(self, limit: int = 20) -> tuple[int, list[Fork]]:
        """How many heights had more than one block on gossip, and the ``limit`` highest."""
        with self._lock:
            return self._forks.count, self._forks.forks(limit)

    def scenes(self) -> dict[str, list[tuple[int, int]]]:
        """Per scene, the ``(robot, keyframe)`` pairs seen to observe it (copies)."""
        with self._lock:
            return {name: list(seen) for name, seen in sorted(self._scenes.items())}
