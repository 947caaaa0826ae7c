"""Every decoder raises only its documented error, whatever the bytes.

Binary decoders (``node.codec``, ``node.transaction``, ``node.block``, ``node.wire``) raise only
``DecodeError``; JSON messages (``node.messages.decode_message``) too. Whatever a binary decoder
accepts re-encodes to the same bytes (canonical encodings), so a mutation is either refused or
is itself a canonical encoding of some value.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

import pytest
from fuzz_samples import BINARY, FUZZ, GENESIS, MESSAGES, json_bytes, json_values, mutated
from fuzz_samples import mutated_json as mutated_json_strategy
from hypothesis import given
from hypothesis import strategies as st

from node.block import Block, BlockHeader
from node.codec import decode_proposal, encode_proposal
from node.errors import DecodeError
from node.messages import MESSAGE_TYPES, decode_message, encode_message
from node.transaction import Transaction
from node.wire import (
    HeadAnnouncement,
    PoseGraphChunk,
    SyncRequest,
    decode_sync_reply,
    encode_sync_reply,
    payload_to_json,
)

g = GENESIS
DECODERS: dict[str, Callable[[bytes], Any]] = {
    "proposal": decode_proposal,
    "tx": lambda d: Transaction.decode(d, g.max_tx_bytes),
    "header": BlockHeader.decode,
    "block": lambda d: Block.decode(d, g.max_block_bytes, g.max_block_txs, g.max_tx_bytes),
    "head": HeadAnnouncement.decode,
    "posegraph": PoseGraphChunk.decode,
    "sync_request": SyncRequest.decode,
    "sync_reply": lambda d: decode_sync_reply(d, g.max_block_txs, g.max_tx_bytes),
}


def reencode(kind: str, value: Any) -> bytes:
    if kind == "proposal":
        return encode_proposal(value)
    if kind == "sync_reply":
        return encode_sync_reply(value)
    return bytes(value.encode())


def only_decode_error(kind: str, data: bytes) -> Any:
    """Decode; return the value or None when refused with ``DecodeError``."""
    try:
        return DECODERS[kind](data)
    except DecodeError as exc:
        assert "\n" not in str(exc), "a decode error is one line"
        return None


@pytest.mark.parametrize("kind", sorted(DECODERS))
def test_valid_samples_round_trip(kind: str) -> None:
    assert reencode(kind, DECODERS[kind](BINARY[kind])) == BINARY[kind]


@pytest.mark.parametrize("kind", sorted(DECODERS))
@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes_raise_only_decode_error(kind: str, data: bytes) -> None:
    only_decode_error(kind, data)
    # with the right type and version bytes the decoder goes past the header
    value = only_decode_error(kind, BINARY[kind][:2] + data)
    if value is not None:
        assert reencode(kind, value) == BINARY[kind][:2] + data


@pytest.mark.parametrize("kind", sorted(DECODERS))
@FUZZ
@given(data=st.data())
def test_mutated_encodings_raise_only_decode_error(kind: str, data: st.DataObject) -> None:
    raw = data.draw(mutated(BINARY[kind]))
    value = only_decode_error(kind, raw)
    if value is not None:
        assert reencode(kind, value) == raw


@pytest.mark.parametrize("kind", sorted(DECODERS))
def test_oversized_and_wrong_type_inputs(kind: str) -> None:
    for data in (b"", BINARY[kind] * 2, BINARY[kind] + bytes(9 << 20)):
        assert only_decode_error(kind, data) is None
    data = bytearray(BINARY[kind])
    data[1] = 2  # an unknown version
    with pytest.raises(DecodeError, match="version"):
        DECODERS[kind](bytes(data))
    with pytest.raises(DecodeError):
        DECODERS[kind]("not bytes")  # type: ignore[arg-type]


@pytest.mark.parametrize("topic", ["tx", "block", "head", "posegraph"])
@FUZZ
@given(data=st.data())
def test_json_views_raise_only_decode_error(topic: str, data: st.DataObject) -> None:
    raw = data.draw(st.one_of(mutated(BINARY[topic]), st.binary(max_size=200)))
    try:
        view = payload_to_json(topic, raw)
    except DecodeError:
        return
    assert view["type"] == topic


# -- JSON messages ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_valid_messages_round_trip(name: str) -> None:
    msg = decode_message(MESSAGES[name])
    assert name == msg.TYPE and encode_message(msg) == MESSAGES[name]


@pytest.mark.parametrize("name", sorted(MESSAGES))
@FUZZ
@given(data=st.data())
def test_mutated_messages_raise_only_decode_error(name: str, data: st.DataObject) -> None:
    raw = data.draw(mutated_json_strategy(MESSAGES[name]))
    try:
        msg = decode_message(raw)
    except DecodeError as exc:
        assert "\n" not in str(exc)
        return
    assert type(msg) is MESSAGE_TYPES[msg.TYPE]


@FUZZ
@given(value=json_values, name=st.sampled_from(sorted(MESSAGES)))
def test_any_json_fields_raise_only_decode_error(value: Any, name: str) -> None:
    doc = {"type": name, "v": 1}
    if isinstance(value, dict):
        doc.update(value)
    for raw in (json_bytes(doc), json_bytes(value)):
        with contextlib.suppress(DecodeError):
            decode_message(raw)


@FUZZ
@given(data=st.binary(max_size=300))
def test_random_bytes_are_not_messages(data: bytes) -> None:
    with pytest.raises(DecodeError):
        decode_message(b"\xff" + data)  # never valid UTF-8 JSON
    with contextlib.suppress(DecodeError):
        decode_message(data)


def test_message_size_limit() -> None:
    big = MESSAGES["clock"][:-1] + b"," + b" " * 70_000 + b"}"
    with pytest.raises(DecodeError, match="exceeds"):
        decode_message(big)
