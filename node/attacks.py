"""Byzantine behaviours, selected by the node flag ``--attack KIND[:PARAM]``.

An attack runs where real malicious firmware would: inside the node, on what it sends. Each is
a small value type with ``apply(proposal, rng) -> proposal``; ``rng`` is the node's own seeded
generator, so an attacked run is reproducible.

- ``constant:D``: adds ``+D`` metres to ``dx`` and ``dy`` (sender keyframe frame) of every
  proposal (thesis: ``D = 9``).
- ``random:D``: adds independent ``U[-D, D]`` metres to ``dx`` and ``dy`` (thesis: ``D = 9``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from contracts import LoopClosureProposal
from node.errors import NodeError


class AttackError(NodeError):
    """An ``--attack`` specification that cannot be parsed."""


class Attack(Protocol):
    """A Byzantine distortion of outgoing proposals."""

    @property
    def spec(self) -> str:
        """The ``--attack`` text that built it."""
        ...

    def apply(self, proposal: LoopClosureProposal, rng: np.random.Generator) -> LoopClosureProposal:
        """Return the proposal the Byzantine node actually sends."""
        ...


@dataclass(frozen=True, slots=True)
class ConstantOffset:
    """``+offset`` metres on ``dx`` and ``dy``."""

    offset: float
    spec: str = ""

    def apply(self, proposal: LoopClosureProposal, rng: np.random.Generator) -> LoopClosureProposal:
        """Shift the measured translation by ``(offset, offset)``."""
        dx, dy, dtheta = proposal.transform
        return replace(proposal, transform=(dx + self.offset, dy + self.offset, dtheta))


@dataclass(frozen=True, slots=True)
class RandomOffset:
    """Independent ``U[-bound, bound]`` metres on ``dx`` and ``dy``."""

    bound: float
    spec: str = ""

    def apply(self, proposal: LoopClosureProposal, rng: np.random.Generator) -> LoopClosureProposal:
        """Shift the measured translation by a uniform random vector."""
        ox, oy = rng.uniform(-self.bound, self.bound, size=2)
        dx, dy, dtheta = proposal.transform
        return replace(proposal, transform=(dx + float(ox), dy + float(oy), dtheta))


ATTACK_KINDS = ("constant", "random")


def parse_attack(spec: str | None) -> Attack | None:
    """Parse ``KIND[:PARAM]``; ``None``, ``""`` and ``"none"`` mean honest."""
    if spec is None or spec in ("", "none"):
        return None
    kind, _, param = spec.partition(":")
    try:
        value = float(param) if param else 9.0
    except ValueError as exc:
        raise AttackError(f"attack {spec!r}: parameter {param!r} is not a number") from exc
    if not np.isfinite(value) or value < 0:
        raise AttackError(f"attack {spec!r}: parameter must be a finite number >= 0")
    if kind == "constant":
        return ConstantOffset(value, spec)
    if kind == "random":
        return RandomOffset(value, spec)
    raise AttackError(f"unknown attack {kind!r}; known: {', '.join(ATTACK_KINDS)}")
