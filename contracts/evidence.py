"""Negative evidence: failed cycles, disputes between robots, strikes and flagged senders.

A cycle of loop closures that fails the gate says that at least one of its members is wrong;
alone it does not say which. This module keeps what the contract learns from such failures, as
part of its replicated state (``LoopClosureContract`` feeds it in proposal order, so every
node holds the same evidence), and turns it into decisions only where it is conclusive:

- **Contradictions** (``Contradiction``): every failed mutual pair (``u -> v`` and ``v -> u``
  by two robots) and every failed triangle of three distinct senders, in the order found.
- **Pair tallies** (``pair_tally``): per unordered robot pair, how many of their mutual pairs
  passed and failed the gate. Two robots *dispute* each other once at least
  ``dispute_min_failures`` of their pairs failed and more failed than passed: one of them
  lies about the other, repeatedly (an honest pair fails the 99.99 % gate once in 10,000,
  twice in 10^8).
- **Credible robots**: not flagged and with a validated loop closure (reputation > 0). Only
  credible robots accuse, so a Byzantine robot whose closures never validate cannot accuse
  anybody, however many of them there are.
- **Flagging** (``flag_candidates``): a robot is flagged when at least ``flag_min_accusers``
  credible robots dispute it *and* more credible robots dispute it than agree with it (an
  agreeing robot: a mutual pair passed with it, as often as failed). Candidates are flagged one
  at a time, the largest margin first (ties: lowest id), re-reading credibility after each, so
  a flagged liar's own accusations fall away before anybody else is judged. Also flagged: a
  robot with ``strike_limit`` strikes (proposals refuted by conclusive failed triangles, see
  ``contracts.loop_closure``). A flagged robot is slashed (balance 0), every closure it sent
  is refused and its new proposals are refused.

Why honest robots are never flagged: an honest robot disputes only robots that lie about it.
With ``k`` lying robots that are credible (colluders whose closures validate among
themselves), an honest robot has at most ``k`` credible accusers, and every honest robot that
met it agrees with it; it is flagged only if ``k >= flag_min_accusers`` and the liars outnumber
the honest robots that met it. Byzantines that never validate (constant or random offsets) are
never credible and accuse nobody. docs/contract.md has the arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

RobotPair = tuple[int, int]
"""An unordered robot pair, ``(lower id, higher id)``."""


@dataclass(frozen=True, slots=True)
class Contradiction:
    """A failed cycle: ``members`` (proposal indices, ascending), found by proposal
    ``found_by`` (the highest member). ``kind`` is ``"pair"`` or ``"triangle"``."""

    kind: str
    members: tuple[int, ...]
    found_by: int


def robot_pair(a: int, b: int) -> RobotPair:
    """The unordered pair of ``a`` and ``b``."""
    return (a, b) if a < b else (b, a)


class EvidenceLedger:
    """Failed cycles, pair tallies, strikes and flags (mutable inside the contract only)."""

    def __init__(self) -> None:
        self.contradictions: list[Contradiction] = []
        self.pair_tally: dict[RobotPair, list[int]] = {}
        """Unordered robot pair -> ``[passed, failed]`` mutual pairs."""
        self.strikes: dict[int, int] = {}
        self.flagged: dict[int, int] = {}
        """Flagged robot -> index of the proposal whose execution flagged it."""

    def copy(self) -> EvidenceLedger:
        """An independent copy."""
        other = EvidenceLedger()
        other.contradictions = list(self.contradictions)
        other.pair_tally = {k: list(v) for k, v in self.pair_tally.items()}
        other.strikes = dict(self.strikes)
        other.flagged = dict(self.flagged)
        return other

    def tally_pair(self, a: int, b: int, passed: bool) -> None:
        """Count one mutual pair of robots ``a`` and ``b``."""
        tally = self.pair_tally.setdefault(robot_pair(a, b), [0, 0])
        tally[0 if passed else 1] += 1

    def disputes(self, a: int, b: int, min_failures: int) -> bool:
        """Whether robots ``a`` and ``b`` dispute each other (module docstring)."""
        tally = self.pair_tally.get(robot_pair(a, b))
        return tally is not None and tally[1] >= min_failures and tally[1] > tally[0]

    def agrees(self, a: int, b: int) -> bool:
        """Whether ``a`` and ``b`` passed a mutual pair at least as often as they failed."""
        tally = self.pair_tally.get(robot_pair(a, b))
        return tally is not None and tally[0] >= 1 and tally[0] >= tally[1]

    def flag_candidate(
        self,
        robots: list[int],
        credible: set[int],
        min_failures: int,
        min_accusers: int,
    ) -> int | None:
        """The next robot to flag by disputes, or ``None``: among unflagged ``robots``, those
        disputed by ``>= min_accusers`` credible robots and by more than agree with them; the
        largest margin first, then the lowest id."""
        best: tuple[int, int] | None = None
        for robot in robots:
            if robot in self.flagged:
                continue
            accusers = agreeing = 0
            for other in credible:
                if other == robot:
                    continue
                if self.disputes(robot, other, min_failures):
                    accusers += 1
                elif self.agrees(robot, other):
                    agreeing += 1
            if accusers >= min_accusers and accusers > agreeing:
                key = (accusers - agreeing, -robot)
                if best is None or key > best:
                    best = key
        return None if best is None else -best[1]
