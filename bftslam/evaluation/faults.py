"""The ``faults`` section of a run summary: what a fault schedule did to the swarm's chains.

A ``FaultTimeline`` is fed what a run showed, in any order: the faults injected (``inject``),
each node's head over time (``head``), each node's set of validated loop closures over time
(``validated``) and every block published (``block``). ``report`` folds it into JSON. Pure: no
clock, no I/O.

Two feeders: the in-process swarm samples every node after each step's deliveries (exact, so
``lag_blocks = 0``); a recording gives the node statuses (heads every ``status_interval_s``,
validated sets with every full status) and the recorded blocks, with ``lag_blocks = 1``: a node
one block behind or ahead of another on the same chain agrees with it (the block in flight when
the statuses were taken).

Report (times in simulated seconds; ``LoopClosureKey`` = ``[scene, sender, sender_keyframe,
receiver, receiver_keyframe]``)::

    schedule          the planned events
    injected          the events as done: actual ``t``; kills add persisted_blocks/height
    converged         at the end, every honest running node on one head with one state root
    heights           final head height per honest running node
    down              honest robots still down at the end
    healed_t          when the last fault ended (last heal or restart); reconverged_t, the first
                      time after it that every honest running node agreed; reconverge_s
    heals             per heal: t, converged_t (the first time every honest running node
                      agreed, from the heal on), after_s
    restarts          per restart: robot, killed_t, restarted_t, missed_s, height_at_restart,
                      behind_blocks, caught_up_t (its head first equal to the honest majority's),
                      catch_up_s, persisted_blocks, persisted_blocks_lost
    forks             longest (blocks on the longest branch off the final chain), side_blocks
    reorgs            count (summed over honest nodes and restarts), max_depth
    transactions      orphaned (in side blocks), reincluded (of those, on the final chain),
                      not_reincluded
    loop_closures     validated_ever, validated_final, drops [{t, robot, count, by_reorg}],
                      dropped_by_reorg, dropped_without_reorg, lost [keys], all_survived
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

LoopClosureKey = tuple[str, int, int, int, int]


@dataclass(frozen=True, slots=True)
class _Head:
    t: float
    robot: int
    head: str
    height: int
    state_root: str
    reorgs: int
    reorg_depth: int


@dataclass(frozen=True, slots=True)
class _Validated:
    t: float
    robot: int
    keys: frozenset[LoopClosureKey]
    reorgs: int


@dataclass
class FaultTimeline:
    """Observations of one run (see the module docstring); ``lag_blocks`` is 0 or 1."""

    lag_blocks: int = 0
    injected: list[dict[str, Any]] = field(default_factory=list)
    heads: list[_Head] = field(default_factory=list)
    validated_sets: list[_Validated] = field(default_factory=list)
    blocks: dict[str, tuple[str, int, tuple[str, ...]]] = field(default_factory=dict)
    """``hash -> (parent hash, height, tx ids)`` (hex strings)."""

    def inject(self, event: Mapping[str, Any]) -> None:
        """A fault as done: ``{"t", "action", "robots"?, ...}`` (extra keys are reported)."""
        self.injected.append(dict(event))

    def head(
        self,
        t: float,
        robot: int,
        head: str,
        height: int,
        state_root: str,
        reorgs: int = 0,
        reorg_depth: int = 0,
    ) -> None:
        """Node ``robot``'s head at ``t`` with its reorg counters (since it last started)."""
        self.heads.append(_Head(t, robot, head, height, state_root, reorgs, reorg_depth))

    def validated(
        self, t: float, robot: int, keys: Iterable[LoopClosureKey], reorgs: int = 0
    ) -> None:
        """The loop closures validated on node ``robot``'s canonical chain at ``t``."""
        self.validated_sets.append(_Validated(t, robot, frozenset(keys), reorgs))

    def block(self, block_hash: str, parent: str, height: int, tx_ids: Iterable[str]) -> None:
        """A block someone published (duplicates are ignored)."""
        if block_hash not in self.blocks:
            self.blocks[block_hash] = (parent, height, tuple(tx_ids))

    # -- report --------------------------------------------------------------------------------

    def report(
        self, honest: Iterable[int], schedule: list[dict[str, Any]] | None = None
    ) -> dict[str, Any]:
        """The ``faults`` section for the ``honest`` robots (see the module docstring)."""
        fold = _Fold(self, frozenset(honest))
        fold.run()
        final = fold.final_head()
        canonical = self._canonical(final)
        return {
            "schedule": schedule if schedule is not None else [],
            "injected": sorted(self.injected, key=lambda e: float(e.get("t", 0.0))),
            **fold.convergence(),
            "heals": fold.heals,
            "restarts": fold.restarts,
            "forks": self._forks(canonical),
            "reorgs": fold.reorg_summary(),
            "transactions": self._transactions(canonical),
            "loop_closures": fold.loop_closures(final),
        }

    def _canonical(self, head: str | None) -> set[str]:
        chain: set[str] = set()
        while head is not None and head in self.blocks and head not in chain:
            chain.add(head)
            head = self.blocks[head][0]
        return chain

    def _forks(self, canonical: set[str]) -> dict[str, int]:
        depth: dict[str, int] = {}
        for h, (parent, _, _) in sorted(self.blocks.items(), key=lambda kv: kv[1][1]):
            depth[h] = 0 if h in canonical else depth.get(parent, 0) + 1
        side = [h for h in self.blocks if h not in canonical]
        return {"longest": max(depth.values(), default=0), "side_blocks": len(side)}

    def _transactions(self, canonical: set[str]) -> dict[str, int]:
        on_chain = {tx for h in canonical for tx in self.blocks[h][2]}
        orphaned = {tx for h, b in self.blocks.items() if h not in canonical for tx in b[2]}
        return {
            "orphaned": len(orphaned),
            "reincluded": len(orphaned & on_chain),
            "not_reincluded": len(orphaned - on_chain),
        }


def _per_robot(event: Mapping[str, Any], key: str, robot: int) -> Any:
    """``event[key][str(robot)]`` (per-robot figures of a kill or restart), else None."""
    values = event.get(key)
    return values.get(str(robot)) if isinstance(values, Mapping) else None


class _Fold:
    """One pass over the time-ordered faults and observations of a timeline."""

    def __init__(self, timeline: FaultTimeline, honest: frozenset[int]) -> None:
        self.tl = timeline
        self.honest = honest
        self.current: dict[int, _Head | None] = {}
        self.alive = set(honest)
        self.heals: list[dict[str, Any]] = []
        self.restarts: list[dict[str, Any]] = []
        self.killed_at: dict[int, float] = {}
        self.healed_t: float | None = None
        self.reconverged_t: float | None = None
        self.reorgs: dict[tuple[int, int], tuple[int, int]] = {}
        self.incarnation: Counter[int] = Counter()
        self.last_set: dict[int, frozenset[LoopClosureKey]] = {}
        self.last_set_reorgs: dict[int, int] = {}
        self.final_sets: dict[int, frozenset[LoopClosureKey]] = {}
        self.drops: list[dict[str, Any]] = []
        self.ever: set[LoopClosureKey] = set()

    def run(self) -> None:
        items: list[tuple[float, int, int, Any]] = []
        for i, e in enumerate(self.tl.injected):
            items.append((float(e.get("t", 0.0)), 0, i, e))
        for i, h in enumerate(self.tl.heads):
            items.append((h.t, 1, i, h))
        for i, v in enumerate(self.tl.validated_sets):
            items.append((v.t, 2, i, v))
        items.sort(key=lambda x: (x[0], x[1], x[2]))
        n = len(items)
        i = 0
        while i < n:
            t = items[i][0]
            while i < n and items[i][0] == t:
                kind, item = items[i][1], items[i][3]
                if kind == 0:
                    self._fault(t, item)
                elif kind == 1:
                    self._head(item)
                else:
                    self._validated(item)
                i += 1
            self._check(t)

    # -- events ----------------------------------------------------------------------------------

    def _fault(self, t: float, event: Mapping[str, Any]) -> None:
        action = event.get("action")
        robots = [r for r in event.get("robots") or [] if r in self.honest]
        if action == "kill":
            for r in robots:
                self.alive.discard(r)
                self.current[r] = None
                self.killed_at[r] = t
        elif action == "restart":
            majority = self._majority()
            for r in robots:
                self.alive.add(r)
                self.current[r] = None
                self.incarnation[r] += 1
                self.last_set_reorgs[r] = 0
                killed = self.killed_at.get(r)
                self.restarts.append(
                    {
                        "robot": r,
                        "killed_t": killed,
                        "restarted_t": t,
                        "missed_s": None if killed is None else t - killed,
                        "height_at_restart": None,
                        "majority_height": majority.height if majority else None,
                        "behind_blocks": None,
                        "caught_up_t": None,
                        "catch_up_s": None,
                        "persisted_blocks": _per_robot(event, "persisted_blocks", r),
                        "persisted_blocks_lost": _per_robot(event, "persisted_blocks_lost", r),
                    }
                )
        elif action == "heal":
            self.heals.append({"t": t, "converged_t": None, "after_s": None})
        if action in ("heal", "restart"):
            self.healed_t = t
            self.reconverged_t = None

    def _head(self, h: _Head) -> None:
        if h.robot not in self.alive:
            return
        first = self.current.get(h.robot) is None
        self.current[h.robot] = h
        key = (h.robot, self.incarnation[h.robot])
        reorgs, depth = self.reorgs.get(key, (0, 0))
        self.reorgs[key] = (max(reorgs, h.reorgs), max(depth, h.reorg_depth))
        if first:
            for entry in self.restarts:
                if entry["robot"] == h.robot and entry["height_at_restart"] is None:
                    entry["height_at_restart"] = h.height
                    if entry["majority_height"] is not None:
                        entry["behind_blocks"] = entry["majority_height"] - h.height

    def _validated(self, v: _Validated) -> None:
        if v.robot not in self.alive:
            return
        previous = self.last_set.get(v.robot)
        if previous is not None:
            removed = previous - v.keys
            if removed:
                by_reorg = v.reorgs > self.last_set_reorgs.get(v.robot, 0)
                self.drops.append(
                    {"t": v.t, "robot": v.robot, "count": len(removed), "by_reorg": by_reorg}
                )
        self.last_set[v.robot] = v.keys
        self.last_set_reorgs[v.robot] = v.reorgs
        self.final_sets[v.robot] = v.keys
        self.ever |= v.keys

    # -- agreement -------------------------------------------------------------------------------

    def _same(self, a: str, b: str) -> bool:
        if a == b:
            return True
        if self.tl.lag_blocks < 1:
            return False
        blocks = self.tl.blocks
        return blocks.get(a, ("",))[0] == b or blocks.get(b, ("",))[0] == a

    def _majority(self, exclude: int | None = None) -> _Head | None:
        heads = [
            h
            for r, h in self.current.items()
            if h is not None and r in self.alive and r != exclude and r in self.honest
        ]
        if not heads:
            return None
        counts = Counter(h.head for h in heads)
        return max(heads, key=lambda h: (counts[h.head], h.height, h.head))

    def _agree_all(self) -> bool:
        heads = [self.current.get(r) for r in sorted(self.alive)]
        majority = self._majority()
        if majority is None or any(h is None for h in heads):
            return False
        roots = {h.state_root for h in heads if h is not None and h.head == majority.head}
        return len(roots) == 1 and all(
            h is not None and self._same(h.head, majority.head) for h in heads
        )

    def _check(self, t: float) -> None:
        pending_heals = [h for h in self.heals if h["converged_t"] is None]
        pending_restarts = [r for r in self.restarts if r["caught_up_t"] is None]
        waiting = pending_heals or (self.healed_t is not None and self.reconverged_t is None)
        if waiting and self._agree_all():
            for h in pending_heals:
                h["converged_t"], h["after_s"] = t, t - h["t"]
            if self.healed_t is not None and self.reconverged_t is None:
                self.reconverged_t = t
        for entry in pending_restarts:
            robot = entry["robot"]
            own = self.current.get(robot)
            majority = self._majority(exclude=robot)
            if own is not None and majority is not None and self._same(own.head, majority.head):
                entry["caught_up_t"] = t
                entry["catch_up_s"] = t - entry["restarted_t"]

    # -- summaries -------------------------------------------------------------------------------

    def final_head(self) -> str | None:
        majority = self._majority()
        return None if majority is None else majority.head

    def convergence(self) -> dict[str, Any]:
        heads = {r: self.current.get(r) for r in sorted(self.alive)}
        known = [h for h in heads.values() if h is not None]
        converged = bool(known) and len(known) == len(heads) and len({h.head for h in known}) == 1
        return {
            "converged": converged,
            "state_roots_agree": bool(known) and len({h.state_root for h in known}) == 1,
            "heights": {str(r): None if h is None else h.height for r, h in heads.items()},
            "down": sorted(self.honest - self.alive),
            "healed_t": self.healed_t,
            "reconverged_t": self.reconverged_t,
            "reconverge_s": None
            if self.healed_t is None or self.reconverged_t is None
            else self.reconverged_t - self.healed_t,
        }

    def reorg_summary(self) -> dict[str, int]:
        return {
            "count": sum(r for r, _ in self.reorgs.values()),
            "max_depth": max((d for _, d in self.reorgs.values()), default=0),
        }

    def loop_closures(self, final_head: str | None) -> dict[str, Any]:
        reference: frozenset[LoopClosureKey] = frozenset()
        for robot in sorted(self.final_sets):
            head = self.current.get(robot)
            if robot in self.alive and head is not None and head.head == final_head:
                reference = self.final_sets[robot]
                break
        lost = sorted(self.ever - reference)
        by_reorg = sum(d["count"] for d in self.drops if d["by_reorg"])
        return {
            "validated_ever": len(self.ever),
            "validated_final": len(reference),
            "drops": self.drops,
            "dropped_by_reorg": by_reorg,
            "dropped_without_reorg": sum(d["count"] for d in self.drops) - by_reorg,
            "lost": [list(k) for k in lost],
            "all_survived": not lost,
        }
