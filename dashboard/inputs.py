"""The dashboard's edge: every message, live bytes or recorded JSON, into one typed input.

``normalise(robot, topic, payload, record, trust)`` returns the typed value of one message of the
swarm's key space, whichever form it came in: ``payload`` is a live publication's bytes,
``record`` the recorder's JSON record (``runfiles.recording``, where binary topics are
``node.wire.payload_to_json`` views). Past this module nothing looks at bytes or dicts::

    clock        float (simulated time)         proximity    ProximityGraph
    groundtruth  GroundTruth | RobotStates      run          RunInfo
    status       NodeStatus                     estimate     Estimate
    block        BlockInput                     tx           TxDoc
    head         HeadInput                      sensor       a sensor Message
    posegraph    None (the robot is alive)      control      None

A message that cannot be used raises ``Drop(reason)``; the read model counts it. With a
``Trust`` (the swarm's genesis), live blocks are verified before use: chain id, signer among the
genesis authorities, signature and transaction root (``node.consensus.check_header_stateless``;
drops ``block:<reason>``). A recorded block view carries neither its chain id nor the bytes
its signature covers: only its signer is checked against the genesis. Pure: no I/O.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from typing import Any

from pydantic import ValidationError

from dashboard.documents import BlockDoc, TxDoc
from node.block import Block
from node.consensus import check_header_stateless
from node.documents import Estimate, NodeStatus, RunInfo
from node.errors import DecodeError, InvalidBlock
from node.genesis import Genesis
from node.ledger import genesis_block
from node.messages import (
    ClockTick,
    GroundTruth,
    KeyframeMsg,
    LoopClosureMeasurement,
    ProximityGraph,
    RobotStates,
    SceneObservation,
    decode_message,
)
from node.transaction import Transaction
from node.wire import HeadAnnouncement, block_to_json, transaction_to_json

MAX_JSON_BYTES = 1 << 22


class Drop(Exception):
    """A message the read model does not use; ``reason`` is the counter's name."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class Trust:
    """What the dashboard verifies messages against: the swarm's genesis."""

    genesis: Genesis

    @cached_property
    def robots(self) -> frozenset[int]:
        """The robots of the genesis (the only ids the dashboard keeps state for)."""
        return frozenset(self.genesis.authority_ids)

    @cached_property
    def genesis_head(self) -> str:
        """The hash (hex) of the genesis block: every chain's head at height 0."""
        return genesis_block(self.genesis).hash.hex()

    def verify(self, block: Block) -> None:
        """Chain id, signer among the authorities, signature, transaction root; ``Drop``
        (``block:<reason>``) otherwise."""
        try:
            check_header_stateless(self.genesis, block.header)
        except InvalidBlock as exc:
            raise Drop(f"block:{exc.reason}") from None
        if block.computed_tx_root() != block.header.tx_root:
            raise Drop("block:bad_tx_root")


@dataclass(frozen=True, slots=True)
class BlockInput:
    """A block's JSON view; ``verified``: its signature and chain id were checked."""

    block: BlockDoc
    verified: bool


@dataclass(frozen=True, slots=True)
class HeadInput:
    """A head announcement: height, hash (hex) and, live only, the chain id."""

    height: int
    hash: str
    chain_id: bytes | None


def normalise(
    robot: int | None,
    topic: str,
    payload: bytes | None,
    record: dict[str, Any] | None,
    trust: Trust | None = None,
) -> Any:
    """The typed value of one message (table in the module docstring); ``Drop`` otherwise."""
    if record is not None:
        if not isinstance(record, dict):
            raise Drop("not_object")
        if "undecodable" in record:
            raise Drop(f"undecodable:{record.get('undecodable')}")
    elif not isinstance(payload, (bytes, bytearray)):
        raise Drop("bad_payload")
    if robot is None:
        return _swarm_topic(topic, payload, record)
    return _robot_topic(robot, topic, payload, record, trust)


def json_object(payload: bytes) -> dict[str, Any]:
    """A JSON object of at most ``MAX_JSON_BYTES``; ``Drop`` otherwise."""
    if len(payload) > MAX_JSON_BYTES:
        raise Drop("oversized")
    try:
        value = json.loads(payload.decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise Drop("bad_json") from None
    if not isinstance(value, dict):
        raise Drop("not_object")
    return value


def _reject_constant(name: str) -> Any:
    raise ValueError(f"non-finite number {name}")


def _doc(payload: bytes | None, record: dict[str, Any] | None) -> dict[str, Any]:
    return record if record is not None else json_object(payload or b"")


def _message(payload: bytes | None, record: dict[str, Any] | None) -> Any:
    data = payload if payload is not None else json.dumps(record).encode()
    try:
        return decode_message(bytes(data), max_size=MAX_JSON_BYTES)
    except DecodeError:
        raise Drop("decode_error") from None


def _swarm_topic(topic: str, payload: bytes | None, record: dict[str, Any] | None) -> Any:
    if topic == "clock":
        msg = _message(payload, record)
        if not isinstance(msg, ClockTick):
            raise Drop("bad_clock")
        return float(msg.t)
    if topic == "proximity":
        msg = _message(payload, record)
        if not isinstance(msg, ProximityGraph):
            raise Drop("wrong_type")
        return msg
    if topic == "groundtruth":
        msg = _message(payload, record)
        if not isinstance(msg, RobotStates | GroundTruth):
            raise Drop("wrong_type")
        return msg
    if topic == "run":
        doc = _doc(payload, record)
        if doc.get("type") != "run":
            raise Drop("wrong_type")
        try:
            return RunInfo.from_json(doc)
        except DecodeError:
            raise Drop("bad_run") from None
    return None  # control: nothing to show


def _robot_topic(
    robot: int,
    topic: str,
    payload: bytes | None,
    record: dict[str, Any] | None,
    trust: Trust | None,
) -> Any:
    if topic == "status":
        try:
            status = NodeStatus.from_json(_doc(payload, record))
        except DecodeError:
            raise Drop("bad_status") from None
        if status.robot != robot:
            raise Drop("robot_mismatch")
        return status
    if topic == "estimate":
        try:
            estimate = Estimate.from_json(_doc(payload, record))
        except DecodeError:
            raise Drop("bad_estimate") from None
        if estimate.robot != robot:
            raise Drop("robot_mismatch")
        return estimate
    if topic == "block":
        return _block(payload, record, trust)
    if topic == "tx":
        if record is None:
            try:
                record = transaction_to_json(Transaction.decode(bytes(payload or b"")))
            except DecodeError:
                raise Drop("decode_error") from None
        try:
            return TxDoc.model_validate(_without_type(record))
        except ValidationError:
            raise Drop("bad_tx") from None
    if topic == "head":
        return _head(robot, payload, record)
    if topic == "sensor":
        msg = _message(payload, record)
        if not isinstance(msg, KeyframeMsg | SceneObservation | LoopClosureMeasurement):
            raise Drop("wrong_type")
        return msg
    return None  # posegraph: the robot is alive; chain / state are queryables


def _block(payload: bytes | None, record: dict[str, Any] | None, trust: Trust | None) -> BlockInput:
    verified = False
    if record is None:
        try:
            block = Block.decode(bytes(payload or b""))
        except DecodeError:
            raise Drop("decode_error") from None
        if trust is not None:
            trust.verify(block)
            verified = True
        record = block_to_json(block)
    try:
        doc = BlockDoc.model_validate(_without_type(record))
    except ValidationError:
        raise Drop("bad_block") from None
    if trust is not None and not verified and doc.signer not in trust.robots:
        raise Drop("block:unknown_signer")
    return BlockInput(doc, verified)


def _head(robot: int, payload: bytes | None, record: dict[str, Any] | None) -> HeadInput:
    """A head announcement: live bytes carry the chain id, a recorded JSON view does not."""
    if record is None:
        try:
            ann = HeadAnnouncement.decode(bytes(payload or b""))
        except DecodeError:
            raise Drop("decode_error") from None
        if ann.robot != robot:
            raise Drop("robot_mismatch")
        return HeadInput(ann.height, ann.head_hash.hex(), ann.chain_id)
    height, head_hash = record.get("height"), record.get("hash")
    if record.get("robot") != robot:
        raise Drop("robot_mismatch")
    if not isinstance(height, int) or isinstance(height, bool) or height < 0:
        raise Drop("bad_head")
    if not isinstance(head_hash, str) or len(head_hash) != 64:
        raise Drop("bad_head")
    return HeadInput(height, head_hash.lower(), None)


def _without_type(record: dict[str, Any]) -> dict[str, Any]:
    """A recorded ``payload_to_json`` view without its ``type`` tag."""
    return {k: v for k, v in record.items() if k != "type"}
