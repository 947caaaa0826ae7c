"""Node-to-node wire messages that are not transactions or blocks, and JSON views for recording.

Binary, canonical, versioned (``node.codec``); every decoder is strict and size-limited:

- ``HeadAnnouncement``: ``0x41 'A'``, v1, chain id (32), robot u16, height u64, head hash (32),
  total difficulty u64, then the pose-graph summary: count u16 x (robot u16, keyframes u32).
  Unsigned: a false announcement can only trigger a sync request that the real chain answers.
- ``PoseGraphChunk``: ``0x47 'G'``, v1, chain id, owner u16, first keyframe u32, count u16 x
  (odometry 3 x f64, covariance upper triangle 6 x f64), signature (64) by the owner over all
  preceding bytes. Relayed unchanged, so any node can check the owner signed it.
- ``SyncRequest``: ``0x51 'Q'``, v1, chain id, requester u16, limit u16, locator count u8 x hash.
- ``SyncReply``: ``0x52 'R'``, v1, count u16 x block (u32-length-prefixed ``Block`` encoding).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

from contracts.se2 import Matrix3, Pose2
from node import crypto
from node.block import Block
from node.codec import Reader, Writer, decode_proposal
from node.errors import DecodeError
from node.transaction import Transaction, TxKind

MAGIC_HEAD = 0x41
MAGIC_POSEGRAPH = 0x47
MAGIC_SYNC_REQUEST = 0x51
MAGIC_SYNC_REPLY = 0x52
WIRE_VERSION = 1
HASH_SIZE = 32

MAX_SUMMARY_ROBOTS = 1024
MAX_CHUNK_KEYFRAMES = 256
MAX_LOCATOR = 64
MAX_SYNC_BLOCKS = 64
MAX_HEAD_BYTES = 16 + 32 * 2 + 8 * 2 + 6 * MAX_SUMMARY_ROBOTS
MAX_CHUNK_BYTES = 64 + MAX_CHUNK_KEYFRAMES * 72 + 64
MAX_SYNC_REQUEST_BYTES = 64 + MAX_LOCATOR * 32
MAX_SYNC_REPLY_BYTES = 8 << 20


@dataclass(frozen=True, slots=True)
class HeadAnnouncement:
    """A node's head and how much of each robot's pose graph it holds."""

    chain_id: bytes
    robot: int
    height: int
    head_hash: bytes
    total_difficulty: int
    pose_graph: tuple[tuple[int, int], ...] = ()
    """``(robot, contiguous keyframe count)`` pairs, robots ascending."""

    def encode(self) -> bytes:
        """Canonical bytes."""
        w = Writer().u8(MAGIC_HEAD).u8(WIRE_VERSION).fixed(self.chain_id, HASH_SIZE)
        w.u16(self.robot).u64(self.height).fixed(self.head_hash, HASH_SIZE)
        w.u64(self.total_difficulty).u16(len(self.pose_graph))
        for robot, count in self.pose_graph:
            w.u16(robot).u32(count)
        return w.getvalue()

    @classmethod
    def decode(cls, data: bytes) -> HeadAnnouncement:
        """Strict inverse of ``encode``."""
        _check_size(data, MAX_HEAD_BYTES, "head announcement")
        r = Reader(data)
        r.header(MAGIC_HEAD, (WIRE_VERSION,))
        chain_id, robot, height = r.fixed(HASH_SIZE), r.u16(), r.u64()
        head_hash, total_difficulty = r.fixed(HASH_SIZE), r.u64()
        count = r.u16()
        if count > MAX_SUMMARY_ROBOTS:
            raise DecodeError(f"pose-graph summary of {count} robots exceeds {MAX_SUMMARY_ROBOTS}")
        summary = tuple((r.u16(), r.u32()) for _ in range(count))
        r.finish()
        if any(a[0] >= b[0] for a, b in pairwise(summary)):
            raise DecodeError("pose-graph summary must list robots in ascending order")
        return cls(chain_id, robot, height, head_hash, total_difficulty, summary)


OdometryEntry = tuple[Pose2, Matrix3]
"""``(odometry increment, covariance)`` of one keyframe."""


@dataclass(frozen=True, slots=True)
class PoseGraphChunk:
    """Consecutive keyframes ``first .. first + len(entries) - 1`` of ``owner``'s odometry."""

    chain_id: bytes
    owner: int
    first_keyframe: int
    entries: tuple[OdometryEntry, ...]
    signature: bytes = bytes(64)

    def signing_bytes(self) -> bytes:
        """Everything but the signature."""
        w = Writer().u8(MAGIC_POSEGRAPH).u8(WIRE_VERSION).fixed(self.chain_id, HASH_SIZE)
        w.u16(self.owner).u32(self.first_keyframe).u16(len(self.entries))
        for odometry, cov in self.entries:
            for v in odometry:
                w.f64(v)
            for i in (0, 1, 2, 4, 5, 8):
                w.f64(cov[i])
        return w.getvalue()

    def signed(self, seed: bytes) -> PoseGraphChunk:
        """A copy signed by ``seed``."""
        return PoseGraphChunk(
            self.chain_id,
            self.owner,
            self.first_keyframe,
            self.entries,
            crypto.sign(seed, self.signing_bytes()),
        )

    def verify(self, public_key: bytes) -> bool:
        """True when the owner's key signed this chunk."""
        return crypto.verify(public_key, self.signing_bytes(), self.signature)

    def encode(self) -> bytes:
        """Canonical bytes with the signature."""
        return self.signing_bytes() + self.signature

    @classmethod
    def decode(cls, data: bytes) -> PoseGraphChunk:
        """Strict inverse of ``encode``.

        Chunks are immutable, so decodings of identical bytes are memoised (bounded LRU): every
        neighbour relays the same chunks. Errors are not memoised.
        """
        if isinstance(data, bytes):
            return _decode_chunk_bytes(data)
        return cls._decode(data)

    @classmethod
    def _decode(cls, data: bytes) -> PoseGraphChunk:
        _check_size(data, MAX_CHUNK_BYTES, "pose-graph chunk")
        r = Reader(data)
        r.header(MAGIC_POSEGRAPH, (WIRE_VERSION,))
        chain_id, owner, first, count = r.fixed(HASH_SIZE), r.u16(), r.u32(), r.u16()
        if not 0 < count <= MAX_CHUNK_KEYFRAMES:
            raise DecodeError(f"pose-graph chunk must hold 1..{MAX_CHUNK_KEYFRAMES} keyframes")
        entries = []
        for _ in range(count):
            odometry = (r.f64(), r.f64(), r.f64())
            a, b, c, d, e, f = (r.f64() for _ in range(6))
            entries.append((odometry, (a, b, c, b, d, e, c, e, f)))
        signature = r.fixed(crypto.SIGNATURE_SIZE)
        r.finish()
        if first + count - 1 > 0xFFFFFFFF:
            raise DecodeError("keyframe ids overflow")
        return cls(chain_id, owner, first, tuple(entries), signature)


CHUNK_DECODE_MEMO = 128
"""Decoded chunks remembered. Each costs up to ~95 KB (its bytes and 256 decoded entries) and
decoding precedes every check, so the memo stays small: ~12 MB whatever a flood sends (4,096
held ~390 MB under a chunk flood, ``bench_floods``); the copies of one chunk that a process's
nodes receive arrive together."""


@functools.lru_cache(maxsize=CHUNK_DECODE_MEMO)
def _decode_chunk_bytes(data: bytes) -> PoseGraphChunk:
    return PoseGraphChunk._decode(data)


@dataclass(frozen=True, slots=True)
class SyncRequest:
    """Ask a peer's ``chain`` queryable for the blocks after our block locator."""

    chain_id: bytes
    requester: int
    locator: tuple[bytes, ...]
    limit: int = MAX_SYNC_BLOCKS

    def encode(self) -> bytes:
        """Canonical bytes."""
        w = Writer().u8(MAGIC_SYNC_REQUEST).u8(WIRE_VERSION).fixed(self.chain_id, HASH_SIZE)
        w.u16(self.requester).u16(self.limit).u8(len(self.locator))
        for h in self.locator:
            w.fixed(h, HASH_SIZE)
        return w.getvalue()

    @classmethod
    def decode(cls, data: bytes) -> SyncRequest:
        """Strict inverse of ``encode``."""
        _check_size(data, MAX_SYNC_REQUEST_BYTES, "sync request")
        r = Reader(data)
        r.header(MAGIC_SYNC_REQUEST, (WIRE_VERSION,))
        chain_id, requester, limit, count = r.fixed(HASH_SIZE), r.u16(), r.u16(), r.u8()
        if count > MAX_LOCATOR or not 0 < limit <= MAX_SYNC_BLOCKS:
            raise DecodeError("sync request locator or limit out of range")
        locator = tuple(r.fixed(HASH_SIZE) for _ in range(count))
        r.finish()
        return cls(chain_id, requester, locator, limit)


def encode_sync_reply(blocks: tuple[Block, ...] | list[Block]) -> bytes:
    """``SyncReply`` bytes for the longest prefix of ``blocks`` (ascending heights) that the
    requester accepts (``MAX_SYNC_REPLY_BYTES``); it asks again from there."""
    limit = MAX_SYNC_REPLY_BYTES
    size = 2 + 2
    encoded = []
    for block in blocks:
        data = block.encode()
        if size + 4 + len(data) > limit:
            break
        size += 4 + len(data)
        encoded.append(data)
    w = Writer().u8(MAGIC_SYNC_REPLY).u8(WIRE_VERSION).u16(len(encoded))
    for data in encoded:
        w.bytes_(data, limit)
    return w.getvalue()


def decode_sync_reply(data: bytes, max_txs: int = 256, max_tx_bytes: int = 4096) -> list[Block]:
    """Strict inverse of ``encode_sync_reply``."""
    _check_size(data, MAX_SYNC_REPLY_BYTES, "sync reply")
    r = Reader(data)
    r.header(MAGIC_SYNC_REPLY, (WIRE_VERSION,))
    count = r.u16()
    if count > MAX_SYNC_BLOCKS:
        raise DecodeError(f"sync reply of {count} blocks exceeds {MAX_SYNC_BLOCKS}")
    blocks = [
        Block.decode(r.bytes_(MAX_SYNC_REPLY_BYTES), max_txs=max_txs, max_tx_bytes=max_tx_bytes)
        for _ in range(count)
    ]
    r.finish()
    return blocks


def _check_size(data: object, limit: int, what: str) -> None:
    if not isinstance(data, (bytes, bytearray)):
        raise DecodeError(f"{what}: expected bytes")
    if len(data) > limit:
        raise DecodeError(f"{what} of {len(data)} bytes exceeds {limit}")


# -- JSON views for the recorder and the dashboard -----------------------------------------------
# Arrays of objects rather than nested arrays or id-keyed objects, so that a viewer's message
# paths reach every field (runfiles.recording.schemas describes them).


def transaction_to_json(tx: Transaction) -> dict[str, Any]:
    """JSON view of a transaction (the proposal decoded when well-formed)."""
    out: dict[str, Any] = {
        "tx_id": tx.tx_id.hex(),
        "kind": int(tx.kind),
        "sender": tx.sender,
        "nonce": tx.nonce,
        "signature": tx.signature.hex(),
    }
    try:
        if tx.kind == TxKind.COMMIT_ODOMETRY:
            c = tx.odometry()
            out["odometry"] = {"first_keyframe": c.first_keyframe, "increments": len(c.entries)}
            return out
        proposal = decode_proposal(tx.payload)
    except DecodeError as exc:
        out["payload_error"] = str(exc)
        out["payload"] = tx.payload.hex()
        return out
    view = proposal.to_dict()
    if proposal.covariance is not None:  # row-major, as every message writes a covariance
        view["covariance"] = list(proposal.covariance)
    out["proposal"] = view
    return out


def block_to_json(block: Block) -> dict[str, Any]:
    """JSON view of a block with its transactions."""
    h = block.header
    return {
        "hash": block.hash.hex(),
        "height": h.height,
        "parent_hash": h.parent_hash.hex(),
        "timestamp_ms": h.timestamp_ms,
        "signer": h.signer,
        "difficulty": h.difficulty,
        "tx_root": h.tx_root.hex(),
        "state_root": h.state_root.hex(),
        "signature": h.signature.hex(),
        "transactions": [transaction_to_json(tx) for tx in block.transactions],
    }


def payload_to_json(topic: str, payload: bytes) -> dict[str, Any]:
    """Decode a binary payload of ``topic`` (tx, block, head, posegraph) into a JSON view.

    Raises ``DecodeError`` for malformed payloads or unknown topics.
    """
    if topic == "tx":
        return {"type": "tx", **transaction_to_json(Transaction.decode(payload))}
    if topic == "block":
        return {"type": "block", **block_to_json(Block.decode(payload))}
    if topic == "head":
        a = HeadAnnouncement.decode(payload)
        return {
            "type": "head",
            "robot": a.robot,
            "height": a.height,
            "hash": a.head_hash.hex(),
            "total_difficulty": a.total_difficulty,
            "pose_graph": [{"robot": r, "keyframes": n} for r, n in a.pose_graph],
        }
    if topic == "posegraph":
        c = PoseGraphChunk.decode(payload)
        return {
            "type": "posegraph",
            "owner": c.owner,
            "first_keyframe": c.first_keyframe,
            "count": len(c.entries),
            "odometry": [{"dx": dx, "dy": dy, "dtheta": dth} for (dx, dy, dth), _ in c.entries],
            "signature": c.signature.hex(),
        }
    raise DecodeError(f"topic {topic!r} has no binary payload")
