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

import bisect
import hashlib
import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, TypeVar

from contracts.covariance import covariance_problem
from contracts.cycles import cycle_gate
from contracts.evidence import Contradiction, EvidenceLedger
from contracts.odometry import OdometryCommitment, OdometryLog, commitment_problem
from contracts.params import CHI2_3DOF_9999, ContractParams
from contracts.proposal import LoopClosureProposal, Vertex
from contracts.se2 import (
    Matrix3,
    Pose2,
    cycle_covariance,
    cycle_residual,
    mahalanobis_squared,
    wrap_angle,
)

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

STATE_ENCODING_VERSION = 2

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
    BAD_COVARIANCE = "bad_covariance"
    """The covariance fails ``contracts.covariance`` (indefinite, ill-conditioned, or outside
    the sensor model's floors and ceilings)."""
    FLAGGED_SENDER = "flagged_sender"
    """The sender is flagged (``contracts.evidence``): refused on arrival, or, for a proposal
    accepted earlier, refused when its sender was flagged."""
    REFUTED = "refuted"
    """Accepted, then refuted by conclusive failed triangles from ``refute_witnesses``
    distinct third parties (``contracts.evidence``)."""


EVIDENCE_REASONS = frozenset({RefusalReason.FLAGGED_SENDER, RefusalReason.REFUTED})
"""Reasons that can refuse a proposal after it was accepted and staked (by evidence); a
record refused for them with ``LoopClosureRecord.staked`` was on the books as a measurement."""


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
    disputed: bool = False
    """In a failed mutual pair (``contracts.evidence``): its triangles give no support."""
    staked: bool = False
    """Accepted at proposal time (the stake was taken), whatever its status now."""
    paid: bool = False
    """Its stake and reward were paid back (once, on its first validation)."""
    accusers: set[int] = field(default_factory=set)
    """Third parties of conclusive failed triangles holding it (``contracts.evidence``)."""

    @property
    def security_level(self) -> int:
        """Number of distinct robot sets among the accepted triangles holding this closure."""
        return len(self.witnesses)

    @property
    def measured(self) -> bool:
        """Whether it stands as a measurement a robot sent: not refused, or refused only by
        negative evidence (what an unsecured back end would still use)."""
        return self.status is not Status.REFUSED or self.reason in EVIDENCE_REASONS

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
            self.disputed,
            self.staked,
            self.paid,
            set(self.accusers),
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
    newly_revoked: tuple[int, ...] = ()
    """Earlier validated closures that this proposal's evidence turned back to pending or
    refused (never with ``negative_evidence`` off)."""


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


IDENTITY_GEOMETRY: EdgeGeometry = (0.0, 0.0, 0.0, 1.0, 0.0, (0.0,) * 9)
"""The identity transform with zero covariance, as ``EdgeGeometry``."""


def pair_holds(g1: EdgeGeometry, g2: EdgeGeometry, params: ContractParams) -> bool:
    """Gate of a mutual pair ``u -> v``, ``v -> u``: the 2-cycle residual ``T_1 T_2`` against
    the same tolerances and chi-square threshold as a triangle, with covariance
    ``Ad(T_1) S_1 Ad(T_1)^T + S_2`` (``fast_triangle_holds`` with the identity, zero
    covariance, as its middle edge; the chi-square test runs when both carry a covariance)."""
    if g1[5] is None or g2[5] is None:
        middle: EdgeGeometry = (0.0, 0.0, 0.0, 1.0, 0.0, None)
        return fast_triangle_holds(g1, middle, g2, params)
    return fast_triangle_holds(g1, IDENTITY_GEOMETRY, g2, params)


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
        self.evidence = EvidenceLedger()
        self._triangles_of: dict[int, list[int]] = {}
        """Record index -> positions in ``triangles`` of the accepted triangles holding it."""
        self._failed_of: dict[int, list[int]] = {}
        """Record index -> positions in ``evidence.contradictions`` of its failed triangles."""
        self._gate_cache: dict[tuple[int, int, int], bool] | None = None
        """Precomputed triangle gates ``(new, q, r) -> holds`` (``contracts.batch``)."""
        self._credible: frozenset[int] = frozenset()
        self._tally_dirty = False
        self.odometry: dict[int, OdometryLog] = {a: OdometryLog() for a in self.balances}
        """Each robot's signed odometry (``commit_odometry``)."""
        self._odometry_digest: dict[int, bytes] = {}
        self._by_tail: dict[tuple[int, int], list[tuple[int, int]]] = {}
        """``(sender, receiver)`` -> sorted ``(sender keyframe, index)``."""
        self._by_head: dict[tuple[int, int], list[tuple[int, int]]] = {}
        """``(sender, receiver)`` -> sorted ``(receiver keyframe, index)``."""
        self._cycle_seen: set[tuple[int, ...]] = set()
        """Triangles (sorted members) already gated by a search."""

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

    def flagged_senders(self) -> list[int]:
        """Robots flagged by negative evidence (``contracts.evidence``), ascending: slashed,
        every closure they sent refused."""
        return sorted(self.evidence.flagged)

    def status_of(self, index: int) -> tuple[Status, RefusalReason | None, int]:
        """``(status, reason, security level)`` of proposal ``index``."""
        r = self.records[index]
        return r.status, r.reason, r.security_level

    # -- transition ----------------------------------------------------------------------------

    def propose(self, proposal: LoopClosureProposal) -> ProposalOutcome:
        """Apply one proposal (already checked by ``LoopClosureProposal.validated``)."""
        if self.params.negative_evidence:
            return self._propose_with_evidence(proposal)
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
        record = LoopClosureRecord(index, proposal, Status.PENDING, staked=True, paid=False)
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
                member.paid = True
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
        params = self.params
        cov = proposal.covariance
        if cov is not None and (
            covariance_problem(
                cov,
                params.sensor_sigma_translation,
                params.sensor_sigma_rotation,
                params.covariance_ratio,
                params.max_condition,
            )
            is not None
        ):
            return RefusalReason.BAD_COVARIANCE
        if proposal.sender in self.evidence.flagged:
            return RefusalReason.FLAGGED_SENDER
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

    # -- with negative evidence (contracts.evidence) -------------------------------------------

    def _propose_with_evidence(self, proposal: LoopClosureProposal) -> ProposalOutcome:
        """``propose`` with negative evidence: mutual pairs and failed triangles are recorded,
        disputed closures give no support, refuted and flagged senders' closures are refused,
        and support lost to evidence turns validated closures back to pending."""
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
        records = self.records
        evidence = self.evidence
        self.balances[sender] -= params.stake
        record = LoopClosureRecord(index, proposal, Status.PENDING, staked=True)
        record.geometry = edge_geometry(proposal)
        records.append(record)
        self._by_edge[edge_key] = index
        touched: set[int] = set()
        # The mutual pair: the reverse measurement of the same two keyframes.
        reverse = self._by_edge.get((scene, *head, *tail))
        if reverse is not None and records[reverse].status is not Status.REFUSED:
            partner = records[reverse]
            holds = pair_holds(partner.geometry, record.geometry, params)  # type: ignore[arg-type]
            evidence.tally_pair(sender, partner.proposal.sender, holds)
            self._tally_dirty = True
            if not holds:
                evidence.contradictions.append(Contradiction("pair", (reverse, index), index))
                record.disputed = True
                if not partner.disputed:
                    partner.disputed = True
                    touched.update(self._support_neighbours(reverse))
        new_triangles, failed = self._cycles_with_evidence(record, scene, tail, head)
        for triangle in new_triangles:
            touched.update(triangle)
        if params.odometry_cycles:
            new_triangles += self._odometry_cycles(record, touched, failed)
            self._index_pairs(record)
        out_edges = self._out_edges.setdefault((scene, tail), {})
        out_edges[head] = index
        self._in_edges.setdefault((scene, head), {})[tail] = index
        validated: list[int] = []
        revoked: list[int] = []
        conclusive: set[int] = set(failed)
        self._settle(touched, conclusive, validated, revoked, index)
        return ProposalOutcome(
            index,
            record.status,
            record.reason,
            tuple(new_triangles),
            tuple(sorted(set(validated) - set(revoked))),
            tuple(sorted(set(revoked) - set(validated))),
        )

    def _cycles_with_evidence(
        self, record: LoopClosureRecord, scene: str, tail: Vertex, head: Vertex
    ) -> tuple[list[Triangle], list[int]]:
        """Gate every triangle ``new -> q -> r`` the new record closes with two other robots;
        register the accepted ones (``triangles``, ``_triangles_of``) and record the failed
        ones as contradictions (``_failed_of``). Returns the accepted triangles and the
        positions of the new contradictions."""
        accepted: list[Triangle] = []
        failed: list[int] = []
        out_of_head = self._out_edges.get((scene, head))
        into_tail = self._in_edges.get((scene, tail))
        if not out_of_head or not into_tail:
            return accepted, failed
        thirds = out_of_head.keys() & into_tail.keys()
        p = record.proposal
        records, params, index = self.records, self.params, record.index
        cache = self._gate_cache
        contradictions = self.evidence.contradictions
        for w in sorted(thirds, key=out_of_head.__getitem__):
            if w[0] in (p.sender, p.receiver):
                continue
            q_index, r_index = out_of_head[w], into_tail[w]
            holds = None if cache is None else cache.get((index, q_index, r_index))
            if holds is None:
                holds = fast_triangle_holds(
                    record.geometry,  # type: ignore[arg-type]
                    records[q_index].geometry,  # type: ignore[arg-type]
                    records[r_index].geometry,  # type: ignore[arg-type]
                    params,
                )
            triangle = (q_index, r_index, index) if q_index < r_index else (r_index, q_index, index)
            self._cycle_seen.add(triangle)
            if holds:
                position = len(self.triangles)
                self.triangles.append(triangle)
                accepted.append(triangle)
                for member in triangle:
                    self._triangles_of.setdefault(member, []).append(position)
            else:
                position = len(contradictions)
                contradictions.append(Contradiction("triangle", triangle, index))
                failed.append(position)
                for member in triangle:
                    self._failed_of.setdefault(member, []).append(position)
        return accepted, failed

    def _support_neighbours(self, index: int) -> set[int]:
        """Members of the accepted triangles holding ``index`` (whose support it gives)."""
        out: set[int] = set()
        triangles = self.triangles
        for position in self._triangles_of.get(index, ()):
            out.update(triangles[position])
        return out

    def _third(self, triangle: Sequence[int], member: int) -> int:
        """The robot of ``triangle`` that is neither ``member``'s sender nor its receiver."""
        p = self.records[member].proposal
        for other in triangle:
            robot = self.records[other].proposal.sender
            if robot != p.sender and robot != p.receiver:
                return robot
        raise AssertionError("a triangle has three distinct robots")  # pragma: no cover

    def _counts(self, triangle: Triangle) -> bool:
        """Whether an accepted triangle gives support: no member refused or disputed."""
        records = self.records
        for member in triangle:
            r = records[member]
            if r.disputed or r.status is Status.REFUSED:
                return False
        return True

    def _settle(
        self,
        touched: set[int],
        conclusive: set[int],
        validated: list[int],
        revoked: list[int],
        newest: int,
    ) -> None:
        """Bring support, statuses, refutations and flags to their fixed point.

        ``touched``: records whose support may have changed; ``conclusive``: contradictions to
        test for refutation. Loops until nothing changes: refusals (refuted, flagged) touch the
        members of their triangles, validations make failed triangles conclusive.
        """
        params, records, evidence = self.params, self.records, self.evidence
        while True:
            for i in sorted(touched):
                self._recount(records[i], validated, revoked)
            touched = set()
            # A validated record can make its failed triangles conclusive.
            for i in validated:
                conclusive.update(self._failed_of.get(i, ()))
            refused: list[int] = []
            for position in sorted(conclusive):
                self._test_conclusive(evidence.contradictions[position], refused)
            conclusive = set()
            credible = frozenset(
                r for r, rep in self.reputation.items() if rep > 0 and r not in evidence.flagged
            )
            if credible != self._credible:
                self._credible = credible
                self._tally_dirty = True
            while self._tally_dirty:
                self._tally_dirty = False
                robot = evidence.flag_candidate(
                    list(self.balances),
                    set(self._credible),
                    params.dispute_min_failures,
                    params.flag_min_accusers,
                )
                if robot is not None:
                    self._flag(robot, newest, refused, revoked)
            for robot, strikes in sorted(evidence.strikes.items()):
                if strikes >= params.strike_limit and robot not in evidence.flagged:
                    self._flag(robot, newest, refused, revoked)
            for i in refused:
                touched.update(self._support_neighbours(i))
            if not touched:
                return

    def _recount(self, record: LoopClosureRecord, validated: list[int], revoked: list[int]) -> None:
        """Recompute ``record``'s witnesses from its counting triangles; validate or revoke."""
        if record.status is Status.REFUSED:
            return
        index = record.index
        triangles = self.triangles
        witnesses = {
            self._third(triangles[t], index)
            for t in self._triangles_of.get(index, ())
            if self._counts(triangles[t])
        }
        old_level = len(record.witnesses)
        record.witnesses = witnesses
        level = len(witnesses)
        sender = record.proposal.sender
        params = self.params
        if record.status is Status.VALIDATED:
            if level >= params.security_threshold:
                self._add_reputation(sender, level - old_level)
            else:
                record.status = Status.PENDING
                self._add_reputation(sender, -old_level)
                revoked.append(index)
        elif level >= params.security_threshold:
            record.status = Status.VALIDATED
            self.reputation[sender] += level
            if not record.paid:
                record.paid = True
                self.balances[sender] += params.stake + params.reward
            validated.append(index)

    def _test_conclusive(self, contradiction: Contradiction, refused: list[int]) -> None:
        """A failed triangle whose two other members are validated accuses the third, through
        its third party (when credible); ``refute_witnesses`` distinct accusers beyond its own
        witnesses, and more accusers than witnesses, refute it (a strike for its sender)."""
        records, params = self.records, self.params
        members = contradiction.members
        live = [records[m] for m in members]
        if any(r.status is Status.REFUSED for r in live):
            return
        for m in members:
            record = records[m]
            others = [records[o] for o in members if o != m]
            if not all(o.status is Status.VALIDATED and not o.disputed for o in others):
                continue
            accuser = self._third(members, m)
            if accuser not in self._credible or accuser == record.proposal.sender:
                continue
            record.accusers.add(accuser)
            beyond = record.accusers - record.witnesses
            if (
                len(beyond) >= params.refute_witnesses
                and len(record.accusers) > len(record.witnesses)
                and record.status is not Status.REFUSED
            ):
                self._refuse(record, RefusalReason.REFUTED, refused)
                sender = record.proposal.sender
                self.evidence.strikes[sender] = self.evidence.strikes.get(sender, 0) + 1

    def _add_reputation(self, robot: int, delta: int) -> None:
        """Change ``robot``'s reputation by ``delta``, never below 0 (``penalise`` zeroes it)."""
        self.reputation[robot] = max(0, self.reputation[robot] + delta)

    def _refuse(self, record: LoopClosureRecord, reason: RefusalReason, refused: list[int]) -> None:
        """Refuse an accepted record by evidence: out of the indexes, its reputation back."""
        if record.status is Status.VALIDATED:
            self._add_reputation(record.proposal.sender, -len(record.witnesses))
        record.status = Status.REFUSED
        record.reason = reason
        record.witnesses = set()
        p = record.proposal
        tail, head = (p.sender, p.sender_keyframe), (p.receiver, p.receiver_keyframe)
        out_edges = self._out_edges.get((p.scene, tail))
        if out_edges is not None and out_edges.get(head) == record.index:
            del out_edges[head]
        in_edges = self._in_edges.get((p.scene, head))
        if in_edges is not None and in_edges.get(tail) == record.index:
            del in_edges[tail]
        refused.append(record.index)

    def _flag(self, robot: int, newest: int, refused: list[int], revoked: list[int]) -> None:
        """Flag ``robot``: slashed (balance 0), every closure it sent refused."""
        self.evidence.flagged[robot] = newest
        self.balances[robot] = 0
        self._tally_dirty = True
        for record in self.records:
            if record.proposal.sender == robot and record.status is not Status.REFUSED:
                if record.status is Status.VALIDATED:
                    revoked.append(record.index)
                self._refuse(record, RefusalReason.FLAGGED_SENDER, refused)
        self._credible = self._credible - {robot}

    # -- signed odometry and cycles through it (contracts.odometry, contracts.cycles) ----------

    def commit_odometry(self, commitment: OdometryCommitment) -> str | None:
        """Extend ``commitment.robot``'s signed odometry; ``None`` when accepted, else why not
        (``unknown_robot``, or ``contracts.odometry.commitment_problem``'s reason)."""
        log = self.odometry.get(commitment.robot)
        if log is None:
            return "unknown_robot"
        params = self.params
        problem = commitment_problem(
            commitment,
            log.next_keyframe,
            params.odometry_variance_floor,
            params.odometry_variance_ceiling,
            params.odometry_max_condition,
        )
        if problem is not None:
            return problem
        log.extend(commitment.entries)
        digest = self._odometry_digest.get(commitment.robot, b"")
        for increment, covariance in commitment.entries:
            digest = hashlib.sha256(digest + struct.pack(">12d", *increment, *covariance)).digest()
        self._odometry_digest[commitment.robot] = digest
        return None

    def _piece(self, record: LoopClosureRecord) -> tuple[Pose2, Matrix3]:
        """A closure as a cycle piece; the sensor model's covariance when it carries none."""
        p = record.proposal
        if p.covariance is not None:
            return p.transform, p.covariance
        st, sr = self.params.sensor_sigma_translation, self.params.sensor_sigma_rotation
        return p.transform, (st * st, 0.0, 0.0, 0.0, st * st, 0.0, 0.0, 0.0, sr * sr)

    def _near(
        self,
        table: dict[tuple[int, int], list[tuple[int, int]]],
        key: tuple[int, int],
        kf: int,
        nearest: int | None = None,
    ) -> list[int]:
        """Indices of live closures in ``table[key]`` (sorted ``(keyframe, index)``) whose
        keyframe is within ``max_odometry_span`` of ``kf``; with ``nearest``, only that many,
        nearest first (ties: lower index)."""
        rows = table.get(key)
        if not rows:
            return []
        span = self.params.max_odometry_span
        lo = bisect.bisect_left(rows, (kf - span, -1))
        hi = bisect.bisect_right(rows, (kf + span, 2**62))
        records = self.records
        live = [(k, i) for k, i in rows[lo:hi] if records[i].status is not Status.REFUSED]
        if nearest is not None and len(live) > nearest:
            live = sorted(live, key=lambda row: (abs(row[0] - kf), row[1]))[:nearest]
        return [i for _, i in live]

    def _odometry_cycles(
        self, record: LoopClosureRecord, touched: set[int], failed: list[int]
    ) -> list[Triangle]:
        """Pairwise consistency and triangles of the new closure through signed odometry
        (``contracts.cycles``): pairs tally agreement or dispute (a failed pair disputes both
        closures, as a failed mutual pair), triangles of three senders add support or
        contradictions. Per third robot, the ``max_cycle_candidates`` nearest closures on each
        side are paired and the as many nearest pairs gated; only informative cycles decide."""
        params, records = self.params, self.records
        p = record.proposal
        a_robot, a_kf, b_robot, b_kf = p.sender, p.sender_keyframe, p.receiver, p.receiver_keyframe
        odom_a, odom_b = self.odometry.get(a_robot), self.odometry.get(b_robot)
        if odom_a is None or odom_b is None:
            return []
        span, limit = params.max_odometry_span, params.max_cycle_candidates
        chi2 = params.chi2_threshold if params.chi2_threshold > 0 else CHI2_3DOF_9999
        sigma_max = params.cycle_sigma_max
        piece_n = self._piece(record)
        index = record.index
        evidence = self.evidence
        # Pairs: closures b2 -> a2 sent by B.
        pairs = []
        for m in self._near(self._by_tail, (b_robot, a_robot), b_kf):
            q = records[m].proposal
            if abs(q.receiver_keyframe - a_kf) > span:
                continue
            if q.sender_keyframe == b_kf and q.receiver_keyframe == a_kf and q.scene == p.scene:
                continue  # the mutual pair, gated already
            pairs.append((abs(q.sender_keyframe - b_kf) + abs(q.receiver_keyframe - a_kf), m))
        for _, m in sorted(pairs)[:limit]:
            q = records[m].proposal
            seg_b = odom_b.segment(b_kf, q.sender_keyframe)
            seg_a = odom_a.segment(q.receiver_keyframe, a_kf)
            if seg_b is None or seg_a is None:
                continue
            holds = cycle_gate([piece_n, seg_b, self._piece(records[m]), seg_a], chi2, sigma_max)
            if holds is None:
                continue
            evidence.tally_pair(a_robot, b_robot, holds)
            self._tally_dirty = True
            if not holds:
                evidence.contradictions.append(Contradiction("pair", (m, index), index))
                record.disputed = True
                if not records[m].disputed:
                    records[m].disputed = True
                    touched.update(self._support_neighbours(m))
        # Triangles: z2 = b2 -> c1 sent by B, z3 = c2 -> a2 sent by C.
        accepted: list[Triangle] = []
        for c_robot in sorted(self.odometry):
            if c_robot in (a_robot, b_robot):
                continue
            z2s = self._near(self._by_tail, (b_robot, c_robot), b_kf, limit)
            if not z2s:
                continue
            z3s = self._near(self._by_head, (c_robot, a_robot), a_kf, limit)
            if not z3s:
                continue
            candidates = []
            for j in z2s:
                q = records[j].proposal
                for k in z3s:
                    r = records[k].proposal
                    if abs(r.sender_keyframe - q.receiver_keyframe) > span:
                        continue
                    triangle = tuple(sorted((index, j, k)))
                    if triangle in self._cycle_seen:
                        continue
                    cost = (
                        abs(q.sender_keyframe - b_kf)
                        + abs(r.sender_keyframe - q.receiver_keyframe)
                        + abs(r.receiver_keyframe - a_kf)
                    )
                    candidates.append((cost, j, k, triangle))
            if not candidates:
                continue
            odom_c = self.odometry[c_robot]
            for _, j, k, triangle in sorted(candidates)[:limit]:
                q, r = records[j].proposal, records[k].proposal
                seg_b = odom_b.segment(b_kf, q.sender_keyframe)
                seg_c = odom_c.segment(q.receiver_keyframe, r.sender_keyframe)
                seg_a = odom_a.segment(r.receiver_keyframe, a_kf)
                if seg_b is None or seg_c is None or seg_a is None:
                    continue
                pieces = [piece_n, seg_b, self._piece(records[j]), seg_c]
                pieces += [self._piece(records[k]), seg_a]
                holds = cycle_gate(pieces, chi2, sigma_max)
                if holds is None:
                    continue
                self._cycle_seen.add(triangle)
                t3: Triangle = triangle  # type: ignore[assignment]
                if holds:
                    position = len(self.triangles)
                    self.triangles.append(t3)
                    accepted.append(t3)
                    touched.update(t3)
                    for member in t3:
                        self._triangles_of.setdefault(member, []).append(position)
                else:
                    position = len(evidence.contradictions)
                    evidence.contradictions.append(Contradiction("triangle", t3, index))
                    failed.append(position)
                    for member in t3:
                        self._failed_of.setdefault(member, []).append(position)
        return accepted

    def _index_pairs(self, record: LoopClosureRecord) -> None:
        """Index the new closure by robot pair for the odometry-cycle search."""
        p = record.proposal
        key = (p.sender, p.receiver)
        bisect.insort(self._by_tail.setdefault(key, []), (p.sender_keyframe, record.index))
        bisect.insort(self._by_head.setdefault(key, []), (p.receiver_keyframe, record.index))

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
        other.evidence = self.evidence.copy()
        other._triangles_of = {k: list(v) for k, v in self._triangles_of.items()}
        other._failed_of = {k: list(v) for k, v in self._failed_of.items()}
        other._gate_cache = None
        other._credible = self._credible
        other._tally_dirty = self._tally_dirty
        other.odometry = {k: v.copy() for k, v in self.odometry.items()}
        other._odometry_digest = dict(self._odometry_digest)
        other._by_tail = {k: list(v) for k, v in self._by_tail.items()}
        other._by_head = {k: list(v) for k, v in self._by_head.items()}
        other._cycle_seen = set(self._cycle_seen)
        return other

    def encode_state(self) -> bytes:
        """Canonical bytes of the whole state (for the ledger's state root).

        Layout (big-endian): version u8; account count u32, then per account ascending
        ``id u32, balance i64, reputation i64``; record count u32, then per record
        ``status u8, reason u8, level u32, evidence bits u8 (1 disputed, 2 staked, 4 paid),
        scene length u16, scene utf-8, sender u32, sender_kf u64, receiver u32,
        receiver_kf u64``; triangle count u32, then ``3 x u32``; then the evidence
        (``contracts.evidence``): contradiction count u32, each ``member count u8, members
        u32...``; pair-tally count u32, each ``robot u32, robot u32, passed u32, failed u32``
        ascending; strike count u32, each ``robot u32, strikes u32``; flagged count u32, each
        ``robot u32, at u32``; then the signed odometry: robot count u32, each ``robot u32,
        next keyframe u32, digest 32`` (the digest chains ``sha256(digest | 12 x f64)`` over
        its increments and covariances).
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
                    f">BBIBH{len(scene)}sIQIQ",
                    _STATUS_CODE[r.status],
                    _REASON_CODE[r.reason] if r.reason else 0,
                    r.security_level,
                    r.disputed | (r.staked << 1) | (r.paid << 2),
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
        evidence = self.evidence
        parts.append(struct.pack(">I", len(evidence.contradictions)))
        for c in evidence.contradictions:
            parts.append(struct.pack(f">B{len(c.members)}I", len(c.members), *c.members))
        parts.append(struct.pack(">I", len(evidence.pair_tally)))
        for pair in sorted(evidence.pair_tally):
            parts.append(struct.pack(">IIII", *pair, *evidence.pair_tally[pair]))
        parts.append(struct.pack(">I", len(evidence.strikes)))
        for robot in sorted(evidence.strikes):
            parts.append(struct.pack(">II", robot, evidence.strikes[robot]))
        parts.append(struct.pack(">I", len(evidence.flagged)))
        for robot in sorted(evidence.flagged):
            parts.append(struct.pack(">II", robot, evidence.flagged[robot]))
        parts.append(struct.pack(">I", len(self._odometry_digest)))
        for robot in sorted(self._odometry_digest):
            log = self.odometry[robot]
            parts.append(struct.pack(">II", robot, log.next_keyframe))
            parts.append(self._odometry_digest[robot])
        return b"".join(parts)

    def state_digest(self) -> bytes:
        """SHA-256 of ``encode_state()``."""
        return hashlib.sha256(self.encode_state()).digest()
