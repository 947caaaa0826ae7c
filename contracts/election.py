"""Sender election: which robot of a meeting pair measures and proposes the loop closure.

A triangle needs three edges head-to-tail (``u -> v -> w -> u``) sent by three different robots,
so the orientation of each new pair matters. Every node and the simulator's front end call this
same pure function on the edges already proposed at the scene, so they agree on the sender.
"""

from __future__ import annotations

from collections.abc import Collection

from contracts.proposal import Vertex

Edge = tuple[Vertex, Vertex]
"""A directed loop-closure edge ``(tail, head)`` = ``((sender, kf), (receiver, kf))``."""


def orientation_score(tail: Vertex, head: Vertex, edges: Collection[Edge]) -> tuple[int, int, int]:
    """Score of proposing ``tail -> head`` given the ``edges`` already at the scene.

    For every vertex ``w`` of a third robot seen at the scene, the directed cycle
    ``tail -> head -> w -> tail`` is *blocked* when ``w -> head`` or ``tail -> w`` was proposed
    (it can never close), and otherwise holds ``k`` of its two other edges. Returns
    ``(is_new, completed, extended)`` compared lexicographically: ``is_new = 0`` when this very
    orientation was already proposed; ``completed`` counts cycles with ``k = 2`` (a triangle
    closes now); ``extended`` counts open paths it extends that can still close (``k = 1``).
    """
    edge_set = set(edges)
    is_new = 0 if (tail, head) in edge_set else 1
    thirds = {v for edge in edge_set for v in edge if v[0] not in (tail[0], head[0])}
    completed = extended = 0
    for w in thirds:
        if (w, head) in edge_set or (tail, w) in edge_set:
            continue
        present = ((head, w) in edge_set) + ((w, tail) in edge_set)
        if present == 2:
            completed += 1
        elif present == 1:
            extended += 1
    return (is_new, completed, extended)


def elect_sender(a: Vertex, b: Vertex, edges: Collection[Edge]) -> Edge:
    """Return the elected orientation ``(tail, head)`` for robots ``a`` and ``b`` meeting.

    Rule (brief, sec. 6): complete a triangle first, then extend a path, then a fixed
    tie-break: the vertex with the lower ``(robot, keyframe)`` sends. ``edges`` are the
    directed edges already proposed at this scene. Raises ``ValueError`` when ``a`` and ``b``
    belong to the same robot.
    """
    if a[0] == b[0]:
        raise ValueError("a loop closure needs two different robots")
    low, high = (a, b) if a < b else (b, a)
    forward = orientation_score(low, high, edges)
    backward = orientation_score(high, low, edges)
    return (high, low) if backward > forward else (low, high)
