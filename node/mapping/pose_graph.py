"""Pose-graph value types: odometry chains per robot and inter-robot loop closures.

No GTSAM here: these are plain, immutable (edges) or single-owner (``PoseGraph``) values that the
node runtime fills from its ledger and its own odometry. ``node.mapping.pgo`` turns them into a
GTSAM factor graph.

Conventions (``contracts.se2``): a pose is ``(x, y, theta)``; keyframe 0 of every robot is the
origin of that robot's own odometry frame; the odometry of keyframe ``k >= 1`` is the body-frame
relative motion ``inv(P_{k-1}) * P_k``; a loop closure's transform is
``inv(P_sender) * P_receiver``. Covariances are 9 floats, row-major, (x, y, theta), body frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

from contracts.proposal import LoopClosureProposal, Vertex
from contracts.se2 import IDENTITY, Matrix3, Pose2, se2_compose

DEFAULT_ODOMETRY_COVARIANCE: Matrix3 = (1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4)
"""Used for keyframe 0, which has no odometry of its own (sigma 0.01 m / 0.01 rad)."""


def is_covariance(covariance: Matrix3) -> bool:
    """True when ``covariance`` is 9 finite floats forming a symmetric positive-definite 3x3.

    Positive definiteness by Sylvester's criterion (all leading principal minors > 0).
    """
    if len(covariance) != 9 or not all(math.isfinite(v) for v in covariance):
        return False
    a = covariance
    scale = max(abs(v) for v in a) or 1.0
    tol = 1e-9 * scale
    if abs(a[1] - a[3]) > tol or abs(a[2] - a[6]) > tol or abs(a[5] - a[7]) > tol:
        return False
    minor1 = a[0]
    minor2 = a[0] * a[4] - a[1] * a[3]
    det = (
        a[0] * (a[4] * a[8] - a[5] * a[7])
        - a[1] * (a[3] * a[8] - a[5] * a[6])
        + a[2] * (a[3] * a[7] - a[4] * a[6])
    )
    return minor1 > 0.0 and minor2 > 0.0 and det > 0.0


@dataclass(frozen=True, slots=True)
class OdometryEdge:
    """Odometry of ``keyframe`` of ``robot``: the motion from ``keyframe - 1``, body frame.

    ``covariance`` is the 3x3 covariance of that motion (9 floats, row-major, x, y, theta).
    """

    robot: int
    keyframe: int
    odometry: Pose2
    covariance: Matrix3


@dataclass(frozen=True, slots=True)
class LoopClosureEdge:
    """An inter-robot loop closure: ``transform = inv(P_sender) * P_receiver``.

    ``covariance`` is its body-frame covariance (9 floats) or ``None`` (the optimiser then uses a
    default of 0.05 m / 0.01 rad).
    """

    sender: int
    sender_keyframe: int
    receiver: int
    receiver_keyframe: int
    transform: Pose2
    covariance: Matrix3 | None = None

    @property
    def tail(self) -> Vertex:
        """The sender's vertex ``(robot, keyframe)``."""
        return (self.sender, self.sender_keyframe)

    @property
    def head(self) -> Vertex:
        """The receiver's vertex ``(robot, keyframe)``."""
        return (self.receiver, self.receiver_keyframe)

    @classmethod
    def from_proposal(cls, proposal: LoopClosureProposal) -> LoopClosureEdge:
        """The edge measured by a contract proposal."""
        return cls(
            proposal.sender,
            proposal.sender_keyframe,
            proposal.receiver,
            proposal.receiver_keyframe,
            proposal.transform,
            proposal.covariance,
        )


class PoseGraph:
    """Per-robot odometry chains (keyed by keyframe) and the loop closures known so far.

    Keyframes may arrive out of order or twice: every keyframe is kept, but only the contiguous
    prefix ``0..k`` of a robot is part of the graph (``num_keyframes(robot) == k + 1``); a gap
    hides everything after it until it is filled. Keyframe 0 exists as soon as the robot is known
    (``add_robot`` or any ``add_keyframe``) and sits at the robot's own origin.

    Adding is idempotent: re-adding a keyframe or loop closure is a no-op, and the first version
    of a keyframe wins (a conflicting re-send returns ``False`` and changes nothing).
    """

    def __init__(self) -> None:
        self._edges: dict[int, dict[int, OdometryEdge]] = {}
        self._dead_reckoning: dict[int, list[Pose2]] = {}
        self._loop_closures: list[LoopClosureEdge] = []
        self._loop_closure_set: set[LoopClosureEdge] = set()

    def add_robot(self, robot: int) -> None:
        """Make ``robot`` known, with keyframe 0 at its origin."""
        if robot not in self._edges:
            self._edges[robot] = {0: OdometryEdge(robot, 0, IDENTITY, DEFAULT_ODOMETRY_COVARIANCE)}
            self._dead_reckoning[robot] = [IDENTITY]

    def add_keyframe(
        self,
        robot: int,
        keyframe: int,
        odometry: Pose2 = IDENTITY,
        covariance: Matrix3 = DEFAULT_ODOMETRY_COVARIANCE,
    ) -> bool:
        """Add keyframe ``keyframe`` of ``robot`` with odometry from ``keyframe - 1``.

        Keyframe 0's odometry and covariance are ignored (it is the robot's origin). Returns
        ``True`` when the keyframe is new. Raises ``ValueError`` on a negative keyframe, a
        non-finite odometry or a covariance that is not symmetric positive definite.
        """
        if keyframe < 0:
            raise ValueError(f"keyframe must be >= 0, got {keyframe}")
        self.add_robot(robot)
        chain = self._edges[robot]
        if keyframe in chain:
            return False
        if len(odometry) != 3 or not all(math.isfinite(v) for v in odometry):
            raise ValueError(f"odometry must be 3 finite floats, got {odometry!r}")
        if not is_covariance(covariance):
            raise ValueError(f"covariance must be symmetric positive definite, got {covariance!r}")
        chain[keyframe] = OdometryEdge(
            robot,
            keyframe,
            (float(odometry[0]), float(odometry[1]), float(odometry[2])),
            cast(Matrix3, tuple(float(v) for v in covariance)),
        )
        self._extend_dead_reckoning(robot)
        return True

    def _extend_dead_reckoning(self, robot: int) -> None:
        chain = self._edges[robot]
        poses = self._dead_reckoning[robot]
        while len(poses) in chain:
            poses.append(se2_compose(poses[-1], chain[len(poses)].odometry))

    def add_loop_closure(self, edge: LoopClosureEdge) -> bool:
        """Remember a loop closure (deduplicated); ``True`` when new."""
        if edge in self._loop_closure_set:
            return False
        self._loop_closure_set.add(edge)
        self._loop_closures.append(edge)
        return True

    @property
    def loop_closures(self) -> tuple[LoopClosureEdge, ...]:
        """All loop closures added, in arrival order."""
        return tuple(self._loop_closures)

    def robots(self) -> tuple[int, ...]:
        """Known robots, ascending."""
        return tuple(sorted(self._edges))

    def __contains__(self, robot: object) -> bool:
        return robot in self._edges

    def num_keyframes(self, robot: int) -> int:
        """Length ``k + 1`` of the contiguous prefix ``0..k``; 0 for an unknown robot."""
        poses = self._dead_reckoning.get(robot)
        return 0 if poses is None else len(poses)

    def num_pending(self, robot: int) -> int:
        """Keyframes received beyond the first gap (kept, not yet usable)."""
        return len(self._edges.get(robot, {})) - self.num_keyframes(robot)

    def has_vertex(self, robot: int, keyframe: int) -> bool:
        """True when ``(robot, keyframe)`` lies in the robot's contiguous prefix."""
        return 0 <= keyframe < self.num_keyframes(robot)

    def odometry_edges(self, robot: int) -> list[OdometryEdge]:
        """Odometry edges of keyframes ``1..k`` of the contiguous prefix, in order."""
        chain = self._edges.get(robot, {})
        return [chain[k] for k in range(1, self.num_keyframes(robot))]

    def dead_reckoning(self, robot: int) -> dict[int, Pose2]:
        """Poses of the contiguous prefix in the robot's own frame: ``P_k = P_{k-1} * u_k``."""
        return dict(enumerate(self._dead_reckoning.get(robot, [])))

    def dead_reckoning_pose(self, robot: int, keyframe: int) -> Pose2:
        """One dead-reckoning pose; ``KeyError`` outside the contiguous prefix."""
        if not self.has_vertex(robot, keyframe):
            raise KeyError((robot, keyframe))
        return self._dead_reckoning[robot][keyframe]
