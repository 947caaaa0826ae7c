"""The loop-closure contract: an incremental, deterministic state machine.

Every node runs this same code on the same ordered proposals and reaches the same state. A
proposal ``u -> v`` (sender vertex ``u``, receiver vertex ``v``, at scene ``s``) closes a
triangle with earlier proposals ``v -> w`` and ``w -> u`` at ``s`` when the three robots are
distinct and the SE(2) cycle residual ``T_uv * T_vw * T_wu`` passes the gate. Candidates are
indexed by ``(scene, tail vertex)`` and ``(scene, tail, head)``, so a new proposal inspects only
the triangles it can close: cost O(out-degree of its head), not the thesis's O(n^2) scan.

Security level of a loop closure = number of distinct robot sets among the accepted triangles it
belongs to. It is validated once its level reaches ``params.security_threshold``; its sender
then gets back the stake plus the reward. Reputation of a robot = sum of the security levels of
its validated loop closures.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, TypeVar

from contracts.params import ContractParams
from contracts.proposal import LoopClosureProposal, Vertex
from contracts.se2 import cycle_covariance, cycle_residual, mahalanobis_squared, wrap_angle

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

STATE_ENCODING_VERSION = 1

Num = TypeVar("Num", float, "npt.NDArray[np.float64]")
"""A float or a float64 array: the gate's helpers serve both."""


class Status(StrEnum):
    """Lifecycle of a loop closure in the contract."""

    PENDING = "pending"
    VALIDATED = "validated"
    REFUSED = "refused"


class RefusalReason(StrEnum):
    """Why a proposal was refused; the proposal then changes nothing but its own record."""

    UNKNOWN_SENDER = "unknown_sender"
    UNKNOWN_RECEIVER = "unknown_receiver"
    SELF_LOOP = "self_loop"
    REPLAY = "replay"
    DUPLICATE = "duplicate"
    INSUFFICIENT_BALANCE = "insufficient_balance"


_STATUS_CODE = {Status.PENDING: 0, Status.VALIDATED: 1, Status.REFUSED: 2}
_REASON_CODE = {reason: code for code, reason in enumerate(RefusalReason, start=1)}

Triangle = tuple[int, int, int]
"""Indices of three loop closures forming an accepted triangle, ascending."""


@dataclass(slots=True)
class LoopClosureRecord:
    """The contract's record of one proposal (mutable inside the contract only).

    ``witnesses`` holds, for every accepted triangle the closure belongs to, the robot that is
    neither its sender nor its receiver: the triangle's robot set is ``{sender, receiver, w}``,
    so distinct witnesses are exactly distinct robot sets.
    """

    index: int
    proposal: LoopClosureProposal
    status: Status
    reason: RefusalReason | None = None
    witnesses: set[int] = field(default_factory=set)
    geometry: EdgeGeometry | None = None

    @property
    def security_level(self) -> int:
        """Number of distinct robot sets among the accepted triangles holding this closure."""
        return len(self.witnesses)

    @property
    def robot_sets(self) -> set[frozenset[int]]:
        """Robot sets ``{sender, receiver, witness}`` of the accepted triangles holding it."""
        p = self.proposal
        return {frozenset((p.sender, p.receiver, w)) for w in self.witnesses}

    def clone(self) -> LoopClosureRecord:
        """Return an independent copy."""
        return LoopClosureRecord(
            self.index,
            self.proposal,
            self.status,
            self.reason,
            set(self.witnesses),
            self.geometry,
        )


@dataclass(slots=True)
class ProposalOutcome:
    """What one call to ``LoopClosureContract.propose`` did. Read-only by convention (not
    ``frozen``: one is made per proposal and a frozen dataclass costs a ``__setattr__`` per
    field)."""

    index: int
    status: Status
    reason: RefusalReason | None
    new_triangles: tuple[Triangle, ...]
    newly_validated: tuple[int, ...]


def triangle_holds(
    first: LoopClosureProposal,
    second: LoopClosureProposal,
    third: LoopClosureProposal,
    params: ContractParams,
) -> bool:
    """Gate of a head-to-tail triangle ``first -> second -> third``.

    Holds when the residual ``T_1 T_2 T_3`` has translation norm <= ``translation_tolerance``
    and |rotation| <= ``rotation_tolerance`` and, when all three carry a covariance and
    ``chi2_threshold > 0``, squared Mahalanobis norm <= ``chi2_threshold`` under the covariance
    of ``contracts.se2.cycle_covariance``. The cheap tolerance gate runs first.
    """
    rx, ry, rtheta = cycle_residual(first.transform, second.transform, third.transform)
    if rx * rx + ry * ry > params.translation_tolerance**2:
        return False
    if abs(rtheta) > params.rotation_tolerance:
        return False
    if (
        params.chi2_threshold > 0
        and first.covariance is not None
        and second.covariance is not None
        and third.covariance is not None
    ):
        sigma = cycle_covariance(
            first.transform,
            second.transform,
            first.covariance,
            second.covariance,
            third.covariance,
        )
        d2 = mahalanobis_squared((rx, ry, rtheta), sigma)
        if d2 is None or d2 > params.chi2_threshold:
            return False
    return True


EdgeGeometry = tuple[float, float, float, float, float, tuple[float, ...] | None]
"""Precomputed ``(x, y, theta, cos theta, sin theta, covariance)`` of a proposal's transform."""


def edge_geometry(proposal: LoopClosureProposal) -> EdgeGeometry:
    """Return the ``EdgeGeometry`` of ``proposal`` (computed once per proposal)."""
    x, y, theta = proposal.transform
    return (x, y, theta, math.cos(theta), math.sin(theta), proposal.covariance)


def fast_triangle_holds(
    g1: EdgeGeometry, g2: EdgeGeometry, g3: EdgeGeometry, params: ContractParams
) -> bool:
    """``triangle_holds`` on precomputed geometry, with the SE(2) algebra written out.

    Same formulas as ``contracts.se2``: ``T12 = T1 T2`` with ``cos(t1 + t2) = c1 c2 - s1 s2``,
    residual ``R = T12 T3``; covariance ``A1 S1 A1^T + A12 S2 A12^T + S3`` with
    ``A = [[c, -s, y], [s, c, -x], [0, 0, 1]]`` (``se2_adjoint``); ``r^T Sigma^-1 r`` through
    the adjugate of the symmetric ``Sigma``. The differential tests hold it to the reference,
    and ``contracts.batch.triangle_gates`` is the same arithmetic on arrays.
    """
    x1, y1, t1, c1, s1, cov1 = g1
    x2, y2, t2, c2, s2, cov2 = g2
    x3, y3, t3, _, _, cov3 = g3
    x12, y12, c12, s12, rx, ry = cycle_translation(x1, y1, c1, s1, x2, y2, c2, s2, x3, y3)
    if rx * rx + ry * ry > params.translation_tolerance * params.translation_tolerance:
        return False
    rt = wrap_angle(t1 + t2 + t3)
    if abs(rt) > params.rotation_tolerance:
        return False
    if params.chi2_threshold <= 0 or cov1 is None or cov2 is None or cov3 is None:
        return True
    det, quadratic = chi2_terms(
        _transported(c1, s1, x1, y1, cov1),
        _transported(c12, s12, x12, y12, cov2),
        (cov3[0], cov3[1], cov3[2], cov3[4], cov3[5], cov3[8]),
        rx,
        ry,
        rt,
    )
    if not det > 1e-300:
        return False
    return quadratic / det <= params.chi2_threshold


# The two helpers below use only +, - and *, so they serve floats and numpy arrays alike: the
# batch gate (contracts.batch.triangle_gates) runs the very same operations on arrays.


def cycle_translation(
    x1: Num, y1: Num, c1: Num, s1: Num, x2: Num, y2: Num, c2: Num, s2: Num, x3: Num, y3: Num
) -> tuple[Num, Num, Num, Num, Num, Num]:
    """``(x12, y12, cos t12, sin t12, rx, ry)``: ``T12 = T1 T2`` and the translation of the
    residual ``T12 T3``, from the edges' translations and rotation cosines / sines."""
    x12 = x1 + c1 * x2 - s1 * y2
    y12 = y1 + s1 * x2 + c1 * y2
    c12 = c1 * c2 - s1 * s2
    s12 = s1 * c2 + c1 * s2
    rx = x12 + c12 * x3 - s12 * y3
    ry = y12 + s12 * x3 + c12 * y3
    return x12, y12, c12, s12, rx, ry


def chi2_terms(
    p1: Sequence[Num], p2: Sequence[Num], s3: Sequence[Num], rx: Num, ry: Num, rt: Num
) -> tuple[Num, Num]:
    """``(det Sigma, r^T adj(Sigma) r)``, so ``r^T Sigma^-1 r`` is their quotient, for
    ``Sigma = P1 + P2 + S3`` given as upper triangles ``(00, 01, 02, 11, 12, 22)``."""
    a = p1[0] + p2[0] + s3[0]
    b = p1[1] + p2[1] + s3[1]
    d = p1[2] + p2[2] + s3[2]
    e = p1[3] + p2[3] + s3[3]
    f = p1[4] + p2[4] + s3[4]
    g = p1[5] + p2[5] + s3[5]
    k00 = e * g - f * f
    k01 = d * f - b * g
    k02 = b * f - e * d
    det = a * k00 + b * k01 + d * k02
    k11 = a * g - d * d
    k12 = b * d - a * f
    k22 = a * e - b * b
    quadratic = (
        k00 * rx * rx
        + k11 * ry * ry
        + k22 * rt * rt
        + 2.0 * (k01 * rx * ry + k02 * rx * rt + k12 * ry * rt)
    )
    return det, quadratic


def _transported(
    c: float, s: float, tx: float, ty: float, cov: tuple[float, ...]
) -> tuple[float, float, float, float, float, float]:
    """Upper triangle of ``A cov A^T`` with ``A = [[c, -s, ty], [s, c, -tx], [0, 0, 1]]``."""
    a, b, d, e, f, g = cov[0], cov[1], cov[2], cov[4], cov[5], cov[8]
    m00 = c * a - s * b + ty * d
    m01 = c * b - s * e + ty * f
    m02 = c * d - s * f + ty * g
    m10 = s * a + c * b - tx * d
    m11 = s * b + c * e - tx * f
    m12 = s * d + c * f - tx * g
    return (
        m00 * c - m01 * s + m02 * ty,
        m00 * s + m01 * c - m02 * tx,
        m02,
        m10 * s + m11 * c - m12 * tx,
        m12,
        g,
    )


class LoopClosureContract:
    """Deterministic state of the loop-closure contract.

        ``accounts`` are the robots known to the swarm (the genesis authorities); each starts with
        ``params.initial_balance``. State changes only through ``propose`` (and the ledger's
    ``penalise``).
    """

    def __init__(self, params: ContractParams, accounts: Iterable[int]) -> None:
        self.params = params
        self.balances: dict[int, int] = {a: params.initial_balance for a in sorted(set(accounts))}
        self.reputation: dict[int, int] = dict.fromkeys(self.balances, 0)
        self.records: list[LoopClosureRecord] = []
        self.triangles: list[Triangle] = []
        self._by_edge: dict[tuple[str, int, int, int, int], int] = {}
        # (scene, tail) -> {head: index} and (scene, head) -> {tail: index}, non-refused only.
        self._out_edges: dict[tuple[str, Vertex], dict[Vertex, int]] = {}
        self._in_edges: dict[tuple[str, Vertex], dict[Vertex, int]] = {}

    # -- queries -------------------------------------------------------------------------------

    def record(self, index: int) -> LoopClosureRecord:
        """Return the record of proposal ``index`` (``IndexError`` if unknown)."""
        return self.records[index]

    def edges_at(self, scene: str) -> list[tuple[Vertex, Vertex]]:
        """Directed edges ``(tail, head)`` of the non-refused proposals at ``scene``."""
        out: list[tuple[Vertex, Vertex]] = []
        for (edge_scene, tail), heads in self._out_edges.items():
            if edge_scene == scene:
                out.extend((tail, head) for head in heads)
        return sorted(out)

    def validated_indices(self) -> list[int]:
        """Indices of validated loop closures, ascending."""
        return [r.index for r in self.records if r.status is Status.VALIDATED]

    # -- transition ----------------------------------------------------------------------------

    def propose(self, proposal: LoopClosureProposal) -> ProposalOutcome:
        """Apply one proposal (already checked by ``LoopClosureProposal.validated``)."""
        index = len(self.records)
        sender, scene = proposal.sender, proposal.scene
        tail = (sender, proposal.sender_keyframe)
        head = (proposal.receiver, proposal.receiver_keyframe)
        edge_key = (scene, *tail, *head)
        reason = self._refusal(proposal, edge_key)
        if reason is not None:
            self.records.append(LoopClosureRecord(index, proposal, Status.REFUSED, reason))
            return ProposalOutcome(index, Status.REFUSED, reason, (), ())

        params = self.params
        self.balances[sender] -= params.stake
        record = LoopClosureRecord(index, proposal, Status.PENDING)
        record.geometry = edge_geometry(proposal)
        self.records.append(record)
        self._by_edge[edge_key] = index

        pending_touched: dict[int, LoopClosureRecord] = {}
        new_triangles = self._close_triangles(record, scene, tail, head, pending_touched)
        out_key, in_key = (scene, tail), (scene, head)
        out_edges = self._out_edges.get(out_key)
        if out_edges is None:
            out_edges = self._out_edges[out_key] = {}
        out_edges[head] = index
        in_edges = self._in_edges.get(in_key)
        if in_edges is None:
            in_edges = self._in_edges[in_key] = {}
        in_edges[tail] = index
        if not new_triangles:
            return ProposalOutcome(index, Status.PENDING, None, (), ())

        newly_validated = []
        threshold = params.security_threshold
        for i in sorted(pending_touched):
            member = pending_touched[i]
            level = len(member.witnesses)
            if level >= threshold:
                member.status = Status.VALIDATED
                member_sender = member.proposal.sender
                self.balances[member_sender] += params.stake + params.reward
                self.reputation[member_sender] += level
                newly_validated.append(i)
        return ProposalOutcome(
            index, record.status, None, tuple(new_triangles), tuple(newly_validated)
        )

    def _refusal(
        self, proposal: LoopClosureProposal, edge_key: tuple[str, int, int, int, int]
    ) -> RefusalReason | None:
        balances = self.balances
        if proposal.sender not in balances:
            return RefusalReason.UNKNOWN_SENDER
        if proposal.receiver not in balances:
            return RefusalReason.UNKNOWN_RECEIVER
        if proposal.sender == proposal.receiver:
            return RefusalReason.SELF_LOOP
        existing = self._by_edge.get(edge_key)
        if existing is not None:
            if self.records[existing].proposal == proposal:
                return RefusalReason.REPLAY
            return RefusalReason.DUPLICATE
        if balances[proposal.sender] < self.params.stake:
            return RefusalReason.INSUFFICIENT_BALANCE
        return None

    def _close_triangles(
        self,
        record: LoopClosureRecord,
        scene: str,
        tail: tuple[int, int],
        head: tuple[int, int],
        pending_touched: dict[int, LoopClosureRecord],
    ) -> list[Triangle]:
        """Find the accepted triangles ``new -> q -> r -> new`` and register them.

        ``tail`` / ``head`` are the new record's vertices at ``scene``. Each accepted triangle
        adds its third robot to the witnesses of its three members; a validated member's
        sender gains one reputation per new witness, and pending members land in
        ``pending_touched`` (index -> record) for the caller's threshold check.
        """
        found: list[Triangle] = []
        out_of_head = self._out_edges.get((scene, head))
        if not out_of_head:
            return found
        into_tail = self._in_edges.get((scene, tail))
        if not into_tail:
            return found
        thirds = out_of_head.keys() & into_tail.keys()
        if not thirds:
            return found
        p = record.proposal
        sender, receiver = p.sender, p.receiver
        params = self.params
        records = self.records
        reputation = self.reputation
        geometry = record.geometry
        own_witnesses = record.witnesses
        validated = Status.VALIDATED
        index = record.index
        for w in sorted(thirds, key=out_of_head.__getitem__) if len(thirds) > 1 else thirds:
            witness = w[0]
            if witness in (sender, receiver):
                continue
            q_index, r_index = out_of_head[w], into_tail[w]
            q_record, r_record = records[q_index], records[r_index]
            if not fast_triangle_holds(
                geometry,  # type: ignore[arg-type]
                q_record.geometry,  # type: ignore[arg-type]
                r_record.geometry,  # type: ignore[arg-type]
                params,
            ):
                continue
            # The new record has the highest index of all.
            found.append(
                (q_index, r_index, index) if q_index < r_index else (r_index, q_index, index)
            )
            own_witnesses.add(witness)
            # q runs receiver -> witness (third robot: sender); r runs witness -> sender.
            for member, third in ((q_record, sender), (r_record, receiver)):
                witnesses = member.witnesses
                if member.status is validated:
                    level = len(witnesses)
                    witnesses.add(third)
                    reputation[member.proposal.sender] += len(witnesses) - level
                else:
                    witnesses.add(third)
                    pending_touched[member.index] = member
        if found:
            pending_touched[index] = record
            self.triangles.extend(found)
        return found

    def penalise(self, account: int, amount: int) -> None:
        """Slash ``amount`` of ``account``'s balance (not below 0) and its reputation to 0: the
        ledger's penalty for proven misbehaviour (equivocation). Unknown accounts: no-op."""
        if account in self.balances:
            self.balances[account] = max(0, self.balances[account] - amount)
            self.reputation[account] = 0

    # -- snapshots and digests -----------------------------------------------------------------

    def copy(self) -> LoopClosureContract:
        """Return an independent copy (for re-execution on another branch)."""
        other = LoopClosureContract.__new__(LoopClosureContract)
        other.params = self.params
        other.balances = dict(self.balances)
        other.reputation = dict(self.reputation)
        other.records = [r.clone() for r in self.records]
        other.triangles = list(self.triangles)
        other._by_edge = dict(self._by_edge)
        other._out_edges = {k: dict(v) for k, v in self._out_edges.items()}
        other._in_edges = {k: dict(v) for k, v in self._in_edges.items()}
        return other

    def encode_state(self) -> bytes:
        """Canonical bytes of the whole state (for the ledger's state root).

        Layout (big-endian): version u8; account count u32, then per account ascending
        ``id u32, balance i64, reputation i64``; record count u32, then per record
        ``status u8, reason u8, level u32, scene length u16, scene utf-8, sender u32,
        sender_kf u64, receiver u32, receiver_kf u64``; triangle count u32, then ``3 x u32``.
        """
        parts = [struct.pack(">BI", STATE_ENCODING_VERSION, len(self.balances))]
        for account in sorted(self.balances):
            parts.append(
                struct.pack(">Iqq", account, self.balances[account], self.reputation[account])
            )
        parts.append(struct.pack(">I", len(self.records)))
        for r in self.records:
            p = r.proposal
            scene = p.scene.encode()
            parts.append(
                struct.pack(
                    f">BBIH{len(scene)}sIQIQ",
                    _STATUS_CODE[r.status],
                    _REASON_CODE[r.reason] if r.reason else 0,
                    r.security_level,
                    len(scene),
                    scene,
                    p.sender,
                    p.sender_keyframe,
                    p.receiver,
                    p.receiver_keyframe,
                )
            )
        parts.append(struct.pack(">I", len(self.triangles)))
        parts.extend(struct.pack(">III", *t) for t in self.triangles)
        return b"".join(parts)

    def state_digest(self) -> bytes:
        """SHA-256 of ``encode_state()``."""
        return hashlib.sha256(self.encode_state()).digest()
