"""Thesis-style reference contract, used only by tests and the benchmark.

For every new proposal it scans *all* ordered pairs of earlier proposals for a head-to-tail
triangle containing it (the thesis's nested loops), re-deriving everything from scratch with no
index. Obviously correct, O(n^2) per proposal; the incremental contract must agree with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from contracts import ContractParams, LoopClosureProposal, triangle_holds


@dataclass
class ReferenceRecord:
    proposal: LoopClosureProposal
    status: str
    reason: str | None = None
    robot_sets: set[frozenset[int]] = field(default_factory=set)


class ReferenceContract:
    def __init__(self, params: ContractParams, accounts: list[int]) -> None:
        self.params = params
        self.balances = {a: params.initial_balance for a in accounts}
        self.records: list[ReferenceRecord] = []
        self.triangles: list[tuple[int, int, int]] = []

    def propose(self, p: LoopClosureProposal) -> None:
        reason = None
        if p.sender not in self.balances:
            reason = "unknown_sender"
        elif p.receiver not in self.balances:
            reason = "unknown_receiver"
        elif p.sender == p.receiver:
            reason = "self_loop"
        else:
            for earlier in self.records:
                if earlier.status != "refused" and earlier.proposal.edge_key == p.edge_key:
                    reason = "replay" if earlier.proposal == p else "duplicate"
                    break
        if reason is None and self.balances[p.sender] < self.params.stake:
            reason = "insufficient_balance"
        if reason is not None:
            self.records.append(ReferenceRecord(p, "refused", reason))
            return
        self.balances[p.sender] -= self.params.stake
        new_index = len(self.records)
        self.records.append(ReferenceRecord(p, "pending"))
        for qi, q_rec in enumerate(self.records[:-1]):
            q = q_rec.proposal
            if q_rec.status == "refused" or q.scene != p.scene or q.tail != p.head:
                continue
            for ri, r_rec in enumerate(self.records[:-1]):
                r = r_rec.proposal
                if ri == qi or r_rec.status == "refused" or r.scene != p.scene:
                    continue
                if not (q.head == r.tail and r.head == p.tail):
                    continue
                if len({p.sender, q.sender, r.sender}) != 3:
                    continue
                if not triangle_holds(p, q, r, self.params):
                    continue
                self.triangles.append(tuple(sorted((new_index, qi, ri))))  # type: ignore[arg-type]
                robots = frozenset((p.sender, q.sender, r.sender))
                for i in (new_index, qi, ri):
                    self.records[i].robot_sets.add(robots)
        for rec in self.records:
            if rec.status == "pending" and len(rec.robot_sets) >= self.params.security_threshold:
                rec.status = "validated"
                self.balances[rec.proposal.sender] += self.params.stake + self.params.reward

    def reputation(self) -> dict[int, int]:
        rep = dict.fromkeys(self.balances, 0)
        for rec in self.records:
            if rec.status == "validated":
                rep[rec.proposal.sender] += len(rec.robot_sets)
        return rep
