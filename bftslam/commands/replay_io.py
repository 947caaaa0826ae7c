"""The JSON of ``bftslam contract replay``: proposals in (JSON lines), the outcome out.

Reading (``read_proposals``) has two paths with one meaning:

- **fast**: every line is decoded by msgspec into a ``_ProposalLine`` struct, whose
  annotations carry every type and range ``LoopClosureProposal.validated`` checks (robot ids
  ``0..0xFFFF``, keyframes ``0..0xFFFFFFFF``, scene and descriptor lengths, three or 3 x 3
  numbers, no bool for a number, no unknown field); the two covariance rules msgspec cannot
  state (symmetric within ``1e-9 (1 + |c_ij|)``, positive diagonal) run on one array. msgspec
  refuses ``NaN``, infinities and numbers beyond the float range, as the validation does.
- **exact**: line by line with ``json`` and ``LoopClosureProposal.from_dict``, naming the first
  bad line and why.

Whenever the fast path refuses anything (or meets a line type it has no decoder for) the stream
is read again on the exact path, so what is accepted, the proposals built and every error
message are the exact path's. A line may carry ``"type"``: absent or ``"proposal"`` is a
proposal; ``LINE_TYPES`` lists the others the reader knows (none yet: other types are
refused with their line number).

Writing (``write_outcome``): the document ``replay`` returned for ``json.dumps(...,
separators=(",", ":"))``, byte for byte, written in pieces of ``CHUNK`` loop closures encoded
by msgspec: no 20 MB string is built and nothing is formatted one value at a time.
"""

from __future__ import annotations

import io
import json
import sys
from collections.abc import Callable
from typing import IO, Annotated, Any, Literal

import msgspec
import numpy as np

from bftslam.errors import CliError
from contracts import InvalidProposal, LoopClosureProposal
from contracts.proposal import (
    MAX_DESCRIPTOR_LENGTH,
    MAX_KEYFRAME_ID,
    MAX_ROBOT_ID,
    MAX_SCENE_LENGTH,
)

CHUNK = 1 << 14
"""Loop closures per piece of output."""

_Robot = Annotated[int, msgspec.Meta(ge=0, le=MAX_ROBOT_ID)]
_Keyframe = Annotated[int, msgspec.Meta(ge=0, le=MAX_KEYFRAME_ID)]
_Triple = tuple[float, float, float]


class _ProposalLine(msgspec.Struct, forbid_unknown_fields=True):
    """One proposal line as ``LoopClosureProposal.from_dict`` accepts it."""

    scene: Annotated[str, msgspec.Meta(min_length=1, max_length=MAX_SCENE_LENGTH)]
    sender: _Robot
    sender_keyframe: _Keyframe
    receiver: _Robot
    receiver_keyframe: _Keyframe
    transform: _Triple
    covariance: tuple[_Triple, _Triple, _Triple] | None = None
    sender_pose: _Triple | None = None
    receiver_pose: _Triple | None = None
    descriptor: Annotated[str, msgspec.Meta(max_length=MAX_DESCRIPTOR_LENGTH)] | None = None
    type: Literal["proposal"] | None = None


_DECODER = msgspec.json.Decoder(_ProposalLine)

LINE_TYPES: dict[str, Callable[[dict[str, Any]], Any]] = {}
"""Parsers of typed lines other than proposals (``{"type": NAME, ...}`` -> record)."""


def read_proposals(path: str) -> list[LoopClosureProposal]:
    """Every proposal of the JSON-lines file ``path`` (``-``: standard input), in order; raise
    ``CliError`` naming the first malformed line."""
    try:
        if path == "-":
            data = sys.stdin.buffer.read()
        else:
            with open(path, "rb") as fh:
                data = fh.read()
    except OSError as exc:
        raise CliError(f"{path}: cannot read: {exc.strerror}") from exc
    proposals = _decode_fast(data)
    if proposals is None:
        proposals = _decode_exact(data, path)
    return proposals


def _decode_fast(data: bytes) -> list[LoopClosureProposal] | None:
    """The proposals of ``data``, or ``None`` when the exact path must decide."""
    if data.count(b"\r") != data.count(b"\r\n"):
        return None  # a lone CR ends a line for the exact reader, not for JSON
    decode = _DECODER.decode
    try:
        lines = [decode(text) for text in data.split(b"\n") if text.strip()]
    except (msgspec.DecodeError, UnicodeDecodeError):
        return None
    covariances = [line.covariance for line in lines if line.covariance is not None]
    if covariances and not _covariances_valid(np.asarray(covariances, dtype=np.float64)):
        return None
    cls = LoopClosureProposal
    return [
        cls(
            p.scene,
            p.sender,
            p.sender_keyframe,
            p.receiver,
            p.receiver_keyframe,
            p.transform,
            None if (c := p.covariance) is None else (*c[0], *c[1], *c[2]),
            p.sender_pose,
            p.receiver_pose,
            p.descriptor,
        )
        for p in lines
    ]


def _covariances_valid(cov: np.ndarray) -> bool:
    """``LoopClosureProposal.validated``'s covariance rules over ``(n, 3, 3)`` matrices, with
    the same float operations: ``|c_rc - c_cr| <= 1e-9 (1 + |c_rc|)`` for ``r < c`` and a
    positive diagonal."""
    for r, c in ((0, 1), (0, 2), (1, 2)):
        upper, lower = cov[:, r, c], cov[:, c, r]
        if np.any(np.abs(upper - lower) > 1e-9 * (1 + np.abs(upper))):
            return False
    return bool(np.all(np.diagonal(cov, axis1=1, axis2=2) > 0))


def _decode_exact(data: bytes, path: str) -> list[LoopClosureProposal]:
    """Line by line (universal newlines, as a text file reads): the reference reading, with
    the error of the first bad line."""
    proposals = []
    try:
        for number, line in enumerate(io.TextIOWrapper(io.BytesIO(data), "utf-8"), start=1):
            if not line.strip():
                continue
            try:
                record = _parse_line(json.loads(line), path, number)
            except json.JSONDecodeError as exc:
                raise CliError(f"{path}: line {number}: invalid JSON: {exc.msg}") from exc
            except ValueError:  # json's limit on the digits of an integer
                raise CliError(f"{path}: line {number}: number too long") from None
            except RecursionError:
                raise CliError(f"{path}: line {number}: JSON nested too deeply") from None
            except InvalidProposal as exc:
                raise CliError(f"{path}: line {number}: {exc}") from exc
            if isinstance(record, LoopClosureProposal):
                proposals.append(record)
    except UnicodeDecodeError as exc:
        raise CliError(f"{path}: not UTF-8 text") from exc
    return proposals


def _parse_line(record: Any, path: str, number: int) -> Any:
    """The record of one decoded line: a proposal unless its ``type`` names another kind."""
    kind = record.get("type", "proposal") if isinstance(record, dict) else "proposal"
    if kind == "proposal":
        if isinstance(record, dict):
            record.pop("type", None)
        return LoopClosureProposal.from_dict(record)
    if isinstance(kind, str) and kind in LINE_TYPES:
        return LINE_TYPES[kind](record)
    known = ", ".join(["proposal", *sorted(LINE_TYPES)])
    raise CliError(f"{path}: line {number}: unknown line type {str(kind)[:40]!r} (known: {known})")


_ENCODE = msgspec.json.Encoder().encode


def write_outcome(result: dict[str, Any], out: IO[bytes]) -> None:
    """Write ``result`` (``replay``'s document: ``loop_closures`` first) as compact JSON and a
    newline, the bytes of ``json.dumps(result, separators=(",", ":")) + "\\n"``."""
    loop_closures = result["loop_closures"]
    out.write(b'{"loop_closures":[')
    for start in range(0, len(loop_closures), CHUNK):
        if start:
            out.write(b",")
        out.write(_ENCODE(loop_closures[start : start + CHUNK])[1:-1])
    out.write(b"]")
    for key, value in result.items():
        if key != "loop_closures":
            out.write(b"," + _ENCODE(key) + b":" + _ENCODE(value))
    out.write(b"}\n")
