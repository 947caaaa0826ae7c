"""Whole-stream evaluation of the contract with numpy, for offline replay of large logs.

``LoopClosureContract.propose`` applies one proposal at a time, as a node must: for each it
searches the triangles it closes and gates each in scalar Python. Offline the whole stream is
known, so ``evaluate_stream`` does the search and the gate for all proposals at once and keeps
only the bookkeeping sequential:

1. **Superset.** Without refusals for balance, a proposal is accepted iff its robots are known,
   it is no self-loop and it is the first proposal of its edge. Balance refusals only remove
   edges from that set (a re-proposal of a refused edge is the one exception, below).
2. **Search** (``_candidate_triangles``). Proposal ``n = u -> v`` at scene ``s`` closes
   ``n -> q -> r`` for every earlier ``q`` with tail ``v`` and earlier ``r`` from ``q``'s head
   back to ``u``, whose shared robot is neither ``n``'s sender nor receiver: a join over
   edges sorted by tail, ordered by ``(n, q)`` as ``propose`` meets them.
3. **Gate** (``triangle_gates``): the arithmetic of ``fast_triangle_holds`` operation by
   operation on float64 arrays (IEEE-754 rounding per operation, no fused multiply-add,
   cos / sin from ``math`` as ``edge_geometry``), so its decisions are the scalar gate's bit
   for bit. Triangles holding a rotation outside ``[-pi, pi]`` go through the scalar gate.
4. **Sweep** (``_sweep``): ``propose``'s refusals, stakes, witnesses, validations, rewards and
   reputation in stream order over the precomputed triangles whose members were accepted.

``None`` means "use ``propose``": when a refused-for-balance edge is proposed again and
accepted (its triangles were not searched), or when the rotation tolerance is so wide that
the wrapped rotation residual no longer pins its turn count. The tests hold the outcome to
``propose`` on random and adversarial streams.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from contracts.covariance import covariance_problem
from contracts.loop_closure import (
    EdgeGeometry,
    LoopClosureContract,
    RefusalReason,
    Status,
    _transported,
    chi2_terms,
    cycle_translation,
    edge_geometry,
    fast_triangle_holds,
)
from contracts.params import ContractParams
from contracts.proposal import LoopClosureProposal

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

MAX_BATCH_ROTATION_TOLERANCE = 1.5
"""From this rotation tolerance on, a wrapped residual within it no longer pins the turn count
(``triangle_gates``); such streams go to ``propose``."""

GATE_CHUNK = 1 << 15
"""Rows per ``triangle_gates`` call: its temporaries then stay in cache."""

DENSE_PAIR_TABLE_LIMIT = 1 << 23
"""Largest ``sum over scenes of vertices^2`` for which ``_edge_lookup`` uses a dense table."""

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class StreamOutcome:
    """The contract's final state after a stream, as ``propose`` would leave it.

    ``statuses`` / ``levels`` / ``reasons`` have one entry per proposal (``reasons`` ``None``
    unless refused); ``triangles`` is an ``(k, 3)`` array of ascending member indices in
    ``propose``'s order; ``reputation`` and ``balances`` map every account.
    """

    statuses: list[Status]
    levels: list[int]
    reasons: list[RefusalReason | None]
    triangles: IntArray
    reputation: dict[int, int]
    balances: dict[int, int]


def evaluate_stream(
    proposals: Sequence[LoopClosureProposal], params: ContractParams, accounts: Sequence[int]
) -> StreamOutcome | None:
    """Final contract state after ``proposals`` from a fresh contract with ``accounts``, or
    ``None`` if the stream needs the sequential contract (see the module docstring)."""
    if params.rotation_tolerance >= MAX_BATCH_ROTATION_TOLERANCE:
        return None
    stream = _Stream(proposals, accounts, params)
    superset = stream.superset
    index = np.asarray(superset, dtype=np.int64)
    n_pos, q_pos, r_pos = _candidate_triangles(
        stream.tail[index],
        stream.head[index],
        stream.senders[index],
        stream.receivers[index],
        stream.vertex_scene,
    )
    closing, first, second = index[n_pos], index[q_pos], index[r_pos]
    ok = np.concatenate(
        [
            triangle_gates(
                stream.geometry,
                closing[k : k + GATE_CHUNK],
                first[k : k + GATE_CHUNK],
                second[k : k + GATE_CHUNK],
                params,
            )
            for k in range(0, len(closing), GATE_CHUNK)
        ]
        or [np.zeros(0, dtype=bool)]
    )
    thetas: FloatArray = stream.geometry["t"]  # type: ignore[assignment]
    _gate_wide_rotations(proposals, thetas, closing, first, second, params, ok)
    if params.negative_evidence:
        return _with_evidence(proposals, params, accounts, closing, first, second, ok)
    return _sweep(stream, params, closing[ok], first[ok], second[ok])


def _with_evidence(
    proposals: Sequence[LoopClosureProposal],
    params: ContractParams,
    accounts: Sequence[int],
    closing: IntArray,
    first: IntArray,
    second: IntArray,
    ok: BoolArray,
) -> StreamOutcome:
    """With negative evidence the bookkeeping is the contract's own (failed triangles are
    evidence, refusals by evidence change the candidate set): ``propose`` in order, with
    every triangle's gate, passed or failed, taken from the arrays."""
    contract = LoopClosureContract(params, accounts)
    contract._gate_cache = dict(
        zip(
            zip(closing.tolist(), first.tolist(), second.tolist(), strict=True),
            ok.tolist(),
            strict=True,
        )
    )
    for proposal in proposals:
        contract.propose(proposal)
    contract._gate_cache = None
    records = contract.records
    return StreamOutcome(
        [r.status for r in records],
        [r.security_level for r in records],
        [r.reason for r in records],
        np.asarray(contract.triangles, dtype=np.int64).reshape(-1, 3),
        dict(contract.reputation),
        dict(contract.balances),
    )


class _Stream:
    """What the evaluation needs of the proposals, extracted once: structural refusals
    (unknown robots, self-loops), edge and vertex ids, robots, the gate's geometry arrays
    (``_geometry``), and ``superset``: the first structurally valid proposal of each edge,
    the accepted ones when nobody runs out of balance."""

    def __init__(
        self,
        proposals: Sequence[LoopClosureProposal],
        accounts: Sequence[int],
        params: ContractParams,
    ) -> None:
        known = set(accounts)
        self.proposals = proposals
        self.accounts = sorted(known)
        n = len(proposals)
        self.structural: list[RefusalReason | None] = [None] * n
        edge_ids: dict[tuple[str, int, int, int, int], int] = {}
        vertex_ids: dict[tuple[str, int, int], int] = {}
        scene_ids: dict[str, int] = {}
        vertex_scene: list[int] = []
        self.edge = [-1] * n
        self.superset: list[int] = []
        tails, heads = [0] * n, [0] * n
        for i, p in enumerate(proposals):
            if p.sender not in known:
                self.structural[i] = RefusalReason.UNKNOWN_SENDER
            elif p.receiver not in known:
                self.structural[i] = RefusalReason.UNKNOWN_RECEIVER
            elif p.sender == p.receiver:
                self.structural[i] = RefusalReason.SELF_LOOP
            elif p.covariance is not None and (
                covariance_problem(
                    p.covariance,
                    params.sensor_sigma_translation,
                    params.sensor_sigma_rotation,
                    params.covariance_ratio,
                    params.max_condition,
                )
                is not None
            ):
                self.structural[i] = RefusalReason.BAD_COVARIANCE
            else:
                key = (p.scene, p.sender, p.sender_keyframe, p.receiver, p.receiver_keyframe)
                edge = edge_ids.setdefault(key, len(edge_ids))
                if edge == len(self.superset):
                    self.superset.append(i)
                self.edge[i] = edge
                tails[i] = tail = vertex_ids.setdefault(key[:3], len(vertex_ids))
                heads[i] = head = vertex_ids.setdefault((p.scene, *key[3:]), len(vertex_ids))
                newest = max(tail, head)
                if newest >= len(vertex_scene):  # new vertices at this scene
                    scene = scene_ids.setdefault(p.scene, len(scene_ids))
                    vertex_scene.extend([scene] * (newest + 1 - len(vertex_scene)))
        self.vertex_scene = np.asarray(vertex_scene, dtype=np.int64)
        self.tail = np.asarray(tails, dtype=np.int64)
        self.head = np.asarray(heads, dtype=np.int64)
        self.senders = np.asarray([p.sender for p in proposals], dtype=np.int64)
        self.receivers = np.asarray([p.receiver for p in proposals], dtype=np.int64)
        self.geometry = _geometry(proposals)


def _sweep(
    stream: _Stream,
    params: ContractParams,
    closing: IntArray,
    first: IntArray,
    second: IntArray,
) -> StreamOutcome | None:
    """Replay the contract's bookkeeping over the stream with the triangles precomputed.

    ``closing[t] -> first[t] -> second[t]`` (proposal indices, ordered as ``propose`` meets
    them) are the gated triangles among the superset. The sweep is ``propose`` without the
    search: refusals in order (a broke sender's proposal is refused and its edge stays
    free), then the precomputed triangles whose members were all accepted, then witnesses,
    validation, reward and reputation. ``None`` when a proposal outside the superset is
    accepted (a re-proposal of an edge whose first proposal was refused for its balance):
    its triangles were not computed.
    """
    proposals = stream.proposals
    n = len(proposals)
    senders = stream.senders.tolist()
    receivers = stream.receivers.tolist()
    robot_bit = {robot: 1 << k for k, robot in enumerate(stream.accounts)}
    in_superset = bytearray(n)
    for i in stream.superset:
        in_superset[i] = 1
    starts = np.searchsorted(closing, np.arange(n + 1, dtype=np.int64)).tolist()
    firsts, seconds = first.tolist(), second.tolist()
    edge = stream.edge
    stake, reward, threshold = params.stake, params.reward, params.security_threshold
    balances = dict.fromkeys(stream.accounts, params.initial_balance)
    reputation = dict.fromkeys(stream.accounts, 0)
    reasons = list(stream.structural)
    statuses = [Status.REFUSED] * n
    masks = [0] * n
    levels = [0] * n
    accepted = bytearray(n)
    accepted_edge: dict[int, int] = {}
    kept: list[int] = []
    pending, validated = Status.PENDING, Status.VALIDATED
    for i in range(n):
        if reasons[i] is not None:
            continue
        earlier = accepted_edge.get(edge[i])
        if earlier is not None:
            same = proposals[earlier] == proposals[i]
            reasons[i] = RefusalReason.REPLAY if same else RefusalReason.DUPLICATE
            continue
        sender = senders[i]
        if balances[sender] < stake:
            reasons[i] = RefusalReason.INSUFFICIENT_BALANCE
            continue
        if not in_superset[i]:
            return None
        balances[sender] -= stake
        accepted_edge[edge[i]] = i
        accepted[i] = 1
        statuses[i] = pending
        lo, hi = starts[i], starts[i + 1]
        if lo == hi:
            continue
        receiver = receivers[i]
        sender_bit, receiver_bit = robot_bit[sender], robot_bit[receiver]
        touched = [i]
        own_mask = own_level = 0
        for t in range(lo, hi):
            q, r = firsts[t], seconds[t]
            if not (accepted[q] and accepted[r]):
                continue
            kept.append(t)
            bit = robot_bit[receivers[q]]  # the third robot
            if not own_mask & bit:
                own_mask |= bit
                own_level += 1
            # q runs receiver -> third (its third robot is the sender); r runs third -> sender.
            for member, member_bit in ((q, sender_bit), (r, receiver_bit)):
                mask = masks[member]
                if not mask & member_bit:
                    masks[member] = mask | member_bit
                    levels[member] += 1
                    if statuses[member] is validated:
                        reputation[senders[member]] += 1
                    else:
                        touched.append(member)
        masks[i], levels[i] = own_mask, own_level
        for member in touched:
            if statuses[member] is pending and levels[member] >= threshold:
                statuses[member] = validated
                member_sender = senders[member]
                balances[member_sender] += stake + reward
                reputation[member_sender] += levels[member]
    rows = np.asarray(kept, dtype=np.int64)
    triangles = np.stack([closing[rows], first[rows], second[rows]], 1)
    triangles.sort(axis=1)
    return StreamOutcome(statuses, levels, reasons, triangles, reputation, balances)


def _candidate_triangles(
    tail: IntArray, head: IntArray, senders: IntArray, receivers: IntArray, scene: IntArray
) -> tuple[IntArray, IntArray, IntArray]:
    """Positions ``(n, q, r)`` (into the accepted list) of every head-to-tail triangle closed
    by ``n``: ``tail[q] == head[n]``, ``tail[r] == head[q]``, ``head[r] == tail[n]``,
    ``q, r < n``, and the third robot distinct from ``n``'s two; ordered by ``n``, then
    ``q``. Edges are unique; ``scene[v]`` is the scene of vertex ``v``."""
    m = len(tail)
    if m == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty
    positions = np.arange(m, dtype=np.int64)
    by_tail = np.argsort(tail, kind="stable")  # by tail, then position
    tail_then_position = tail[by_tail] * m + by_tail
    lo = np.searchsorted(tail_then_position, head * m)
    hi = np.searchsorted(tail_then_position, head * m + positions)  # only q earlier than n
    counts = hi - lo
    total = int(counts.sum())
    n_pos = np.repeat(positions, counts)
    q_pos = by_tail[np.repeat(lo - (np.cumsum(counts) - counts), counts) + np.arange(total)]
    r_pos = _edge_lookup(tail, head, scene, head[q_pos], tail[n_pos])
    third = receivers[q_pos]
    keep = (r_pos >= 0) & (r_pos < n_pos) & (third != senders[n_pos])
    keep &= third != receivers[n_pos]
    return n_pos[keep], q_pos[keep], r_pos[keep]


def _edge_lookup(
    tail: IntArray, head: IntArray, scene: IntArray, from_vertex: IntArray, to_vertex: IntArray
) -> IntArray:
    """Position of the edge ``from_vertex[k] -> to_vertex[k]`` (both at one scene), or -1.

    A dense table per scene, indexed by the two vertices' ranks within their scene, when
    small enough; otherwise a binary search over the sorted edge keys."""
    vertices = int(max(tail.max(), head.max())) + 1
    used = np.zeros(vertices, dtype=bool)
    used[tail] = True
    used[head] = True
    ids = np.flatnonzero(used)
    by_scene = ids[np.argsort(scene[ids], kind="stable")]
    scene_of = scene[by_scene]
    group_start = np.searchsorted(scene_of, scene_of)
    rank = np.zeros(vertices, dtype=np.int64)
    rank[by_scene] = np.arange(len(by_scene)) - group_start
    size = np.zeros(vertices, dtype=np.int64)
    size[by_scene] = np.searchsorted(scene_of, scene_of, side="right") - group_start
    scene_start = np.zeros(vertices, dtype=np.int64)
    scenes, first = np.unique(scene_of, return_index=True)
    sizes = size[by_scene[first]]
    offsets = np.cumsum(sizes * sizes) - sizes * sizes
    if int((sizes * sizes).sum()) <= DENSE_PAIR_TABLE_LIMIT:
        offset_of_scene = dict(zip(scenes.tolist(), offsets.tolist(), strict=True))
        scene_start[by_scene] = [offset_of_scene[s] for s in scene_of.tolist()]

        def slot(a: IntArray, b: IntArray) -> IntArray:
            return scene_start[a] + rank[a] * size[a] + rank[b]

        table = np.full(int((sizes * sizes).sum()), -1, dtype=np.int64)
        table[slot(tail, head)] = np.arange(len(tail), dtype=np.int64)
        return table[slot(from_vertex, to_vertex)]
    key = tail * vertices + head
    by_key = np.argsort(key)
    sorted_key = key[by_key]
    wanted = from_vertex * vertices + to_vertex
    at = np.minimum(np.searchsorted(sorted_key, wanted), len(key) - 1)
    return np.where(sorted_key[at] == wanted, by_key[at], -1)


def _geometry(proposals: Sequence[LoopClosureProposal]) -> dict[str, object]:
    """Per proposal: transform, ``math`` cos / sin (as ``edge_geometry``), the covariance
    entries (zeros without one), whether it has one, and ``_transported`` of it."""
    xs, ys, ts, cs, ss, has_cov = [], [], [], [], [], []
    cov = [[0.0] * len(proposals) for _ in range(9)]
    for pos, p in enumerate(proposals):
        x, y, t = p.transform
        xs.append(x)
        ys.append(y)
        ts.append(t)
        cs.append(math.cos(t))
        ss.append(math.sin(t))
        if p.covariance is None:
            has_cov.append(False)
        else:
            has_cov.append(True)
            for k, v in enumerate(p.covariance):
                cov[k][pos] = v
    g: dict[str, object] = {
        "x": np.asarray(xs, dtype=np.float64),
        "y": np.asarray(ys, dtype=np.float64),
        "t": np.asarray(ts, dtype=np.float64),
        "c": np.asarray(cs, dtype=np.float64),
        "s": np.asarray(ss, dtype=np.float64),
        "has_cov": np.asarray(has_cov, dtype=bool),
        "cov": [np.asarray(row, dtype=np.float64) for row in cov],
    }
    g["transported"] = _transported(g["c"], g["s"], g["x"], g["y"], g["cov"])  # type: ignore[arg-type]
    return g


def triangle_gates(
    g: dict[str, object], i1: IntArray, i2: IntArray, i3: IntArray, params: ContractParams
) -> BoolArray:
    """``fast_triangle_holds(g[i1], g[i2], g[i3])`` for every row, on arrays.

    The rotation residual is ``t - k 2 pi`` with ``k = rint(t / 2 pi)``: for rotations in
    ``[-pi, pi]`` the sum lies in ``[-3 pi, 3 pi]`` and, whenever the exact remainder is within
    a tolerance below ``MAX_BATCH_ROTATION_TOLERANCE``, ``k`` is its turn count and the
    subtraction is exact (Sterbenz), so it equals ``math.remainder`` there; outside, both
    exceed the tolerance.
    """
    x, y, t, c, s = (g[k] for k in ("x", "y", "t", "c", "s"))
    cov: list[FloatArray] = g["cov"]  # type: ignore[assignment]
    x1, y1, t1, c1, s1 = x[i1], y[i1], t[i1], c[i1], s[i1]  # type: ignore[index]
    x2, y2, t2, c2, s2 = x[i2], y[i2], t[i2], c[i2], s[i2]  # type: ignore[index]
    x3, y3, t3 = x[i3], y[i3], t[i3]  # type: ignore[index]
    x12, y12, c12, s12, rx, ry = cycle_translation(x1, y1, c1, s1, x2, y2, c2, s2, x3, y3)
    tol = params.translation_tolerance
    holds = ~(rx * rx + ry * ry > tol * tol)
    turn = t1 + t2 + t3
    rt = turn - np.rint(turn / _TWO_PI) * _TWO_PI
    holds &= ~(np.abs(rt) > params.rotation_tolerance)
    if params.chi2_threshold <= 0:
        return holds
    has_cov: BoolArray = g["has_cov"]  # type: ignore[assignment]
    gated = holds & has_cov[i1] & has_cov[i2] & has_cov[i3]
    rows = np.flatnonzero(gated)
    if len(rows) == 0:
        return holds
    j1, j2, j3 = i1[rows], i2[rows], i3[rows]
    p2 = _transported(
        c12[rows],
        s12[rows],
        x12[rows],
        y12[rows],
        [a[j2] for a in cov],  # type: ignore[arg-type]
    )
    transported: tuple[FloatArray, ...] = g["transported"]  # type: ignore[assignment]
    with np.errstate(all="ignore"):
        det, quadratic = chi2_terms(
            [a[j1] for a in transported],
            p2,
            [cov[k][j3] for k in (0, 1, 2, 4, 5, 8)],
            rx[rows],
            ry[rows],
            rt[rows],
        )
        passes = (det > 1e-300) & (quadratic / det <= params.chi2_threshold)
    holds[rows] = passes
    return holds


def _gate_wide_rotations(
    proposals: Sequence[LoopClosureProposal],
    thetas: FloatArray,
    i1: IntArray,
    i2: IntArray,
    i3: IntArray,
    params: ContractParams,
    ok: BoolArray,
) -> None:
    """Re-decide, with the scalar gate, the rows of ``ok`` whose triangle (proposal indices
    ``i1 -> i2 -> i3``) holds a rotation outside ``[-pi, pi]``, which ``triangle_gates`` does
    not cover; ``thetas`` are the proposals' rotations."""
    wide = ~((thetas >= -math.pi) & (thetas <= math.pi))
    if not wide.any():
        return
    rows = np.flatnonzero(wide[i1] | wide[i2] | wide[i3])
    geometry: dict[int, EdgeGeometry] = {}

    def of(i: int) -> EdgeGeometry:
        g = geometry.get(i)
        if g is None:
            g = geometry[i] = edge_geometry(proposals[i])
        return g

    for row in rows.tolist():
        ok[row] = fast_triangle_holds(of(int(i1[row])), of(int(i2[row])), of(int(i3[row])), params)
