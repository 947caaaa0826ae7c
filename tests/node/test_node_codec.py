"""Canonical encodings: round trips and decoder fuzzing (only DecodeError may escape)."""

from __future__ import annotations

import contextlib
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from node_scenarios import FAR, genesis4, produce, seed, tx

from contracts import LoopClosureProposal
from node.block import EMPTY_ROOT, Block, BlockHeader, merkle_root
from node.codec import Reader, Writer, decode_proposal, encode_proposal
from node.crypto import sha256
from node.errors import DecodeError
from node.ledger import Ledger
from node.transaction import Transaction

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

G = genesis4()

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
pose = st.tuples(finite, finite, finite)

proposals = st.builds(
    LoopClosureProposal,
    scene=st.text(min_size=1, max_size=64),
    sender=st.integers(0, 0xFFFF),
    sender_keyframe=st.integers(0, 2**32 - 1),
    receiver=st.integers(0, 0xFFFF),
    receiver_keyframe=st.integers(0, 2**32 - 1),
    transform=pose,
    covariance=st.none() | st.just((0.1, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.01)),
    sender_pose=st.none() | pose,
    receiver_pose=st.none() | pose,
    descriptor=st.none() | st.text(max_size=128),
)


def _sample_block() -> Block:
    ledger = Ledger(G)
    produce(ledger, txs=[tx(G, 0, 0), tx(G, 2, 0)])
    return produce(ledger, txs=[tx(G, 1, 0)])


BLOCK = _sample_block()
TX = BLOCK.transactions[0]


def test_writer_reader_round_trip() -> None:
    data = (
        Writer()
        .u8(7)
        .u16(65535)
        .u32(1)
        .u64(2**64 - 1)
        .i64(-5)
        .f64(-0.0)
        .bytes_(b"abc", 10)
        .str_("hé", 10)
        .getvalue()
    )
    r = Reader(data)
    assert (r.u8(), r.u16(), r.u32(), r.u64(), r.i64()) == (7, 65535, 1, 2**64 - 1, -5)
    f = r.f64()
    assert f == 0.0 and math.copysign(1, f) < 0
    assert r.bytes_(10) == b"abc" and r.str_(10) == "hé"
    r.finish()


@pytest.mark.parametrize(
    "data, call",
    [
        (b"\x00", lambda r: r.u16()),
        (b"\x00\x00\x00\x05ab", lambda r: r.bytes_(10)),
        (b"\x00\x00\x00\x0bhello world", lambda r: r.bytes_(10)),
        (b"\x00\x02\xff\xfe", lambda r: r.str_(10)),
        (Writer().f64(math.nan).getvalue(), lambda r: r.f64()),
        (Writer().f64(math.inf).getvalue(), lambda r: r.f64()),
        (b"\x02", lambda r: r.flag()),
    ],
)
def test_reader_rejects(data: bytes, call: object) -> None:
    with pytest.raises(DecodeError):
        call(Reader(data))  # type: ignore[operator]


def test_trailing_bytes_rejected() -> None:
    with pytest.raises(DecodeError, match="trailing"):
        Transaction.decode(TX.encode() + b"\x00")
    with pytest.raises(DecodeError):
        Block.decode(BLOCK.encode() + b"\x00")


def test_unknown_version_rejected() -> None:
    data = bytearray(TX.encode())
    data[1] = 2
    with pytest.raises(DecodeError, match="version"):
        Transaction.decode(bytes(data))


@FUZZ
@given(proposals)
def test_proposal_round_trip(p: LoopClosureProposal) -> None:
    data = encode_proposal(p)
    q = decode_proposal(data)
    assert q == p
    assert encode_proposal(q) == data


def test_tx_and_block_round_trip() -> None:
    assert Transaction.decode(TX.encode()) == TX
    decoded = Block.decode(BLOCK.encode())
    assert decoded == BLOCK and decoded.hash == BLOCK.hash
    assert BlockHeader.decode(BLOCK.header.encode()) == BLOCK.header
    assert TX.proposal().sender == TX.sender


def test_tx_id_excludes_signature() -> None:
    other = Transaction(TX.kind, TX.chain_id, TX.sender, TX.nonce, TX.payload, bytes(64))
    assert other.tx_id == TX.tx_id and other.encode() != TX.encode()


def test_size_limits() -> None:
    with pytest.raises(DecodeError, match="exceeds"):
        Transaction.decode(TX.encode(), max_size=10)
    with pytest.raises(DecodeError, match="exceeds"):
        Block.decode(BLOCK.encode(), max_size=100)
    with pytest.raises(DecodeError, match="transactions exceed"):
        Block.decode(BLOCK.encode(), max_txs=0)


def test_merkle_root() -> None:
    a, b, c = sha256(b"a"), sha256(b"b"), sha256(b"c")
    la, lb, lc = (sha256(b"\x00" + x) for x in (a, b, c))
    assert merkle_root([]) == EMPTY_ROOT == sha256(b"")
    assert merkle_root([a]) == la
    assert merkle_root([a, b]) == sha256(b"\x01" + la + lb)
    assert merkle_root([a, b, c]) == sha256(b"\x01" + sha256(b"\x01" + la + lb) + lc)
    assert merkle_root([b, a]) != merkle_root([a, b])


DECODERS = [
    decode_proposal,
    Transaction.decode,
    BlockHeader.decode,
    lambda d: Block.decode(d, G.max_block_bytes),
]
VALID = [TX.payload, TX.encode(), BLOCK.header.encode(), BLOCK.encode()]


@FUZZ
@given(st.binary(max_size=600), st.integers(0, 3))
def test_random_bytes_only_decode_error(data: bytes, which: int) -> None:
    with contextlib.suppress(DecodeError):
        DECODERS[which](data)


@FUZZ
@given(st.integers(0, 3), st.data())
def test_mutated_encodings_only_decode_error(which: int, data: st.DataObject) -> None:
    raw = bytearray(VALID[which])
    kind = data.draw(st.sampled_from(["flip", "truncate", "insert"]))
    pos = data.draw(st.integers(0, len(raw) - 1))
    if kind == "flip":
        raw[pos] ^= data.draw(st.integers(1, 255))
    elif kind == "truncate":
        del raw[pos:]
    else:
        raw[pos:pos] = data.draw(st.binary(min_size=1, max_size=8))
    try:
        out = DECODERS[which](bytes(raw))
    except DecodeError:
        return
    # whatever decodes re-encodes to the same bytes (canonical encoding)
    enc = out.encode() if hasattr(out, "encode") else encode_proposal(out)  # type: ignore[union-attr]
    assert enc == bytes(raw)


def test_dev_key_seed_fixture() -> None:
    assert seed(0) == sha256(b"bftslam-dev-key-INSECURE:0")
    assert FAR > 0
