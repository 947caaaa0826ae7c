"""Canonical binary encoding for everything hashed or signed.

Numbers are big-endian and fixed-width; floats are IEEE-754 binary64 big-endian bytes (so they
are bit-identical on every node); bytes and strings are length-prefixed with a declared maximum.
Every top-level encoding starts with a type (magic) byte and a version byte. Decoding is strict:
truncation, trailing bytes, over-long lengths, invalid UTF-8, bad presence flags and (unless
allowed) non-finite floats raise ``DecodeError``; nothing else escapes a decoder.

Encodings are bijective on valid values: ``encode(decode(b)) == b`` whenever ``decode`` accepts
``b``, so hashes of decoded objects are well-defined.
"""

from __future__ import annotations

import functools
import math
import struct

from contracts import InvalidProposal, LoopClosureProposal
from contracts.proposal import MAX_DESCRIPTOR_LENGTH, MAX_SCENE_LENGTH
from node.errors import DecodeError

MAGIC_PROPOSAL = 0x50  # "P"
PROPOSAL_VERSION = 1

_U8 = struct.Struct(">B")
_U16 = struct.Struct(">H")
_U32 = struct.Struct(">I")
_U64 = struct.Struct(">Q")
_I64 = struct.Struct(">q")
_F64 = struct.Struct(">d")


class Writer:
    """Append-only canonical encoder; ``getvalue()`` returns the bytes."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []

    def u8(self, value: int) -> Writer:
        """Unsigned 8-bit."""
        self._parts.append(_U8.pack(value))
        return self

    def u16(self, value: int) -> Writer:
        """Unsigned 16-bit."""
        self._parts.append(_U16.pack(value))
        return self

    def u32(self, value: int) -> Writer:
        """Unsigned 32-bit."""
        self._parts.append(_U32.pack(value))
        return self

    def u64(self, value: int) -> Writer:
        """Unsigned 64-bit."""
        self._parts.append(_U64.pack(value))
        return self

    def i64(self, value: int) -> Writer:
        """Signed 64-bit."""
        self._parts.append(_I64.pack(value))
        return self

    def f64(self, value: float) -> Writer:
        """IEEE-754 binary64, big-endian."""
        self._parts.append(_F64.pack(value))
        return self

    def fixed(self, value: bytes, length: int) -> Writer:
        """Exactly ``length`` raw bytes (no prefix)."""
        if len(value) != length:
            raise ValueError(f"expected {length} bytes, got {len(value)}")
        self._parts.append(bytes(value))
        return self

    def bytes_(self, value: bytes, max_length: int, prefix: int = 4) -> Writer:
        """Length-prefixed bytes (prefix of 1, 2 or 4 bytes)."""
        if len(value) > max_length:
            raise ValueError(f"{len(value)} bytes exceed the maximum {max_length}")
        {1: self.u8, 2: self.u16, 4: self.u32}[prefix](len(value))
        self._parts.append(bytes(value))
        return self

    def str_(self, value: str, max_length: int, prefix: int = 2) -> Writer:
        """Length-prefixed UTF-8; ``max_length`` counts encoded bytes."""
        return self.bytes_(value.encode("utf-8"), max_length, prefix)

    def getvalue(self) -> bytes:
        """The encoded bytes."""
        return b"".join(self._parts)


class Reader:
    """Strict decoder over ``data``; call ``finish()`` to reject trailing bytes."""

    def __init__(self, data: bytes) -> None:
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise DecodeError("expected bytes")
        self._data = bytes(data)
        self._pos = 0

    def _take(self, n: int) -> bytes:
        end = self._pos + n
        if end > len(self._data):
            raise DecodeError(f"truncated: need {n} bytes at offset {self._pos}")
        out = self._data[self._pos : end]
        self._pos = end
        return out

    def u8(self) -> int:
        """Unsigned 8-bit."""
        return int(_U8.unpack(self._take(1))[0])

    def u16(self) -> int:
        """Unsigned 16-bit."""
        return int(_U16.unpack(self._take(2))[0])

    def u32(self) -> int:
        """Unsigned 32-bit."""
        return int(_U32.unpack(self._take(4))[0])

    def u64(self) -> int:
        """Unsigned 64-bit."""
        return int(_U64.unpack(self._take(8))[0])

    def i64(self) -> int:
        """Signed 64-bit."""
        return int(_I64.unpack(self._take(8))[0])

    def f64(self, allow_nonfinite: bool = False) -> float:
        """IEEE-754 binary64; NaN and infinities raise unless ``allow_nonfinite``."""
        value = float(_F64.unpack(self._take(8))[0])
        if not allow_nonfinite and not math.isfinite(value):
            raise DecodeError(f"non-finite float at offset {self._pos - 8}")
        return value

    def flag(self) -> bool:
        """A presence flag: u8 that must be 0 or 1."""
        value = self.u8()
        if value > 1:
            raise DecodeError(f"bad presence flag {value}")
        return value == 1

    def fixed(self, length: int) -> bytes:
        """Exactly ``length`` raw bytes."""
        return self._take(length)

    def bytes_(self, max_length: int, prefix: int = 4) -> bytes:
        """Length-prefixed bytes; a length above ``max_length`` raises."""
        length = {1: self.u8, 2: self.u16, 4: self.u32}[prefix]()
        if length > max_length:
            raise DecodeError(f"length {length} exceeds the maximum {max_length}")
        return self._take(length)

    def str_(self, max_length: int, prefix: int = 2) -> str:
        """Length-prefixed UTF-8."""
        raw = self.bytes_(max_length, prefix)
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DecodeError("invalid utf-8") from exc

    def header(self, magic: int, versions: tuple[int, ...] = (1,)) -> int:
        """Read and check the magic and version bytes; return the version."""
        got = self.u8()
        if got != magic:
            raise DecodeError(f"bad type byte 0x{got:02x}, expected 0x{magic:02x}")
        version = self.u8()
        if version not in versions:
            raise DecodeError(f"unknown version {version}")
        return version

    @property
    def remaining(self) -> int:
        """Bytes not yet read."""
        return len(self._data) - self._pos

    def finish(self) -> None:
        """Raise ``DecodeError`` if bytes are left."""
        if self._pos != len(self._data):
            raise DecodeError(f"{len(self._data) - self._pos} trailing bytes")


# -- loop-closure proposal -------------------------------------------------------------------

_MAX_SCENE_BYTES = 4 * MAX_SCENE_LENGTH
_MAX_DESCRIPTOR_BYTES = 4 * MAX_DESCRIPTOR_LENGTH


def write_proposal(w: Writer, p: LoopClosureProposal) -> None:
    """Append the proposal body (no magic/version).

    Field order: scene str(u16), sender u16, sender_keyframe u32, receiver u16,
    receiver_keyframe u32, transform 3 x f64, then presence flag u8 + value for covariance
    (9 x f64), sender_pose (3 x f64), receiver_pose (3 x f64), descriptor str(u16).
    """
    w.str_(p.scene, _MAX_SCENE_BYTES)
    w.u16(p.sender).u32(p.sender_keyframe).u16(p.receiver).u32(p.receiver_keyframe)
    for v in p.transform:
        w.f64(v)
    for opt in (p.covariance, p.sender_pose, p.receiver_pose):
        if opt is None:
            w.u8(0)
        else:
            w.u8(1)
            for v in opt:
                w.f64(v)
    if p.descriptor is None:
        w.u8(0)
    else:
        w.u8(1).str_(p.descriptor, _MAX_DESCRIPTOR_BYTES)


def read_proposal(r: Reader) -> LoopClosureProposal:
    """Read a proposal body written by ``write_proposal`` and validate it."""
    scene = r.str_(_MAX_SCENE_BYTES)
    sender, sender_kf, receiver, receiver_kf = r.u16(), r.u32(), r.u16(), r.u32()
    transform = (r.f64(), r.f64(), r.f64())
    covariance = tuple(r.f64() for _ in range(9)) if r.flag() else None
    sender_pose = (r.f64(), r.f64(), r.f64()) if r.flag() else None
    receiver_pose = (r.f64(), r.f64(), r.f64()) if r.flag() else None
    descriptor = r.str_(_MAX_DESCRIPTOR_BYTES) if r.flag() else None
    proposal = LoopClosureProposal(
        scene=scene,
        sender=sender,
        sender_keyframe=sender_kf,
        receiver=receiver,
        receiver_keyframe=receiver_kf,
        transform=transform,
        covariance=covariance,  # type: ignore[arg-type]
        sender_pose=sender_pose,
        receiver_pose=receiver_pose,
        descriptor=descriptor,
    )
    try:
        return proposal.validated()
    except InvalidProposal as exc:
        raise DecodeError(f"invalid proposal: {exc}") from exc


def encode_proposal(p: LoopClosureProposal) -> bytes:
    """Top-level encoding: magic 0x50, version 1, body (see ``write_proposal``)."""
    w = Writer().u8(MAGIC_PROPOSAL).u8(PROPOSAL_VERSION)
    write_proposal(w, p.validated())
    return w.getvalue()


def decode_proposal(data: bytes) -> LoopClosureProposal:
    """Inverse of ``encode_proposal``; raises only ``DecodeError``.

    Proposals are immutable, so decodings of identical bytes are memoised (bounded LRU): every
    node executes every transaction, and again on a reorg.
    """
    if isinstance(data, bytes):
        return _decode_proposal_bytes(data)
    return _decode_proposal_uncached(data)


@functools.lru_cache(maxsize=8192)
def _decode_proposal_bytes(data: bytes) -> LoopClosureProposal:
    return _decode_proposal_uncached(data)


def _decode_proposal_uncached(data: bytes) -> LoopClosureProposal:
    r = Reader(data)
    r.header(MAGIC_PROPOSAL, (PROPOSAL_VERSION,))
    p = read_proposal(r)
    r.finish()
    return p
