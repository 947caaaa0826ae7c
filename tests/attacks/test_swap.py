"""``swap``: a real scene descriptor bound to the wrong keyframe never validates."""

from __future__ import annotations

from attack_harness import Swarm

from contracts import Status

SWAPPER = 3


def rendezvous(attack: str | None, revisit_shift: tuple[float, float, float]) -> Swarm:
    """Visit 1: 0, 1 and 3 meet at the plaza (3 at keyframe 5). Visit 2: 3 comes back at
    keyframe 20, ``revisit_shift`` away from its first pose, and measures 0 again."""
    swarm = Swarm(4, {SWAPPER: attack} if attack else {})
    w = swarm.world
    w.around((0.0, 0.0), (0, 1, 3), keyframe=10)
    w.poses[(SWAPPER, 5)] = w.poses.pop((SWAPPER, 10))
    x, y, t = w.poses[(SWAPPER, 5)]
    w.place(SWAPPER, 20, (x + revisit_shift[0], y + revisit_shift[1], t + revisit_shift[2]))
    swarm.measure("plaza", (0, 10), (1, 10))
    swarm.measure("plaza", (1, 10), (SWAPPER, 5))
    swarm.measure("plaza", (SWAPPER, 5), (0, 10))  # visit 1: swapped to keyframe 14
    swarm.advance(20.0)
    swarm.measure("plaza", (SWAPPER, 20), (0, 10))  # visit 2: swapped to keyframe 5
    swarm.advance(20.0)
    return swarm


def test_honest_control_validates() -> None:
    swarm = rendezvous(None, (1.2, -0.8, 0.3))
    assert {r.proposal.sender for r in swarm.validated()} == {0, 1, SWAPPER}


def test_swapped_keyframes_never_validate() -> None:
    swarm = rendezvous("swap", (1.2, -0.8, 0.3))
    mine = swarm.records(SWAPPER)
    assert [r.proposal.sender_keyframe for r in mine] == [14, 5]  # the wrong keyframes
    assert all(r.status is Status.PENDING and r.security_level == 0 for r in mine)
    assert swarm.validated() == []  # the honest legs miss the swapper's true leg too
    assert swarm.nodes[SWAPPER].counters["attack:swapped"] == 2
    assert len(swarm.honest_heads()) == 1


def test_a_swap_onto_a_coincident_keyframe_is_as_good_as_true() -> None:
    """Explains the limit: when the two visits' keyframes coincide (within the tolerances),
    the swapped edge is geometrically the true one, and it validates."""
    swarm = rendezvous("swap", (0.05, 0.02, 0.01))
    assert swarm.record((SWAPPER, 5), (0, 10)).status is Status.VALIDATED
