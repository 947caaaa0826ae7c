"""Each robot's SLAM front end: keyframes, place recognition, rendezvous loop closures.

- Keyframes: a robot takes a keyframe when it has driven ``keyframe_distance`` or turned
  ``keyframe_angle`` (accumulated absolute rotation) since its last one. Its odometry reading
  is the true increment ``inv(P_{k-1}) P_k`` passed through Thrun's model
  (``simulator.odometry``); the dead-reckoned pose is ``pose_k = pose_{k-1} * odometry_k`` in
  the robot's own frame (``pose_0 = (0, 0, 0)``).
- Scenes: a visit to a scene starts at the first keyframe whose true position lies within
  ``scene_radius`` of the centre and ends at the first keyframe outside. The robot's *anchor*
  of a visit is its keyframe nearest the centre during that visit (``reanchor_per_visit``,
  default; otherwise the first visit only); fixing it emits a ``SceneObservation``. A robot
  keeps its ``anchors_per_scene`` most recent anchors per scene. Anchors are therefore
  keyframes already published.
- Rendezvous: when two robots are within ``comm_range`` and both have anchors at a scene, every
  pair of their kept anchor vertices there that has not been measured yet is measured: the
  sender is elected with ``contracts.elect_sender`` on the edges already measured at the scene
  and one ``LoopClosureMeasurement`` is emitted, ``transform = inv(G_s) G_r * exp(n)``, ``G``
  the true keyframe poses and ``n ~ N(0, diag(st^2, st^2, sr^2))`` body-frame noise. With
  ``mutual_loop_closures`` (default) the other robot measures too: the reverse orientation
  follows at once with its own noise (the contract's edges are directed, so both are distinct
  proposals, each staked by its own sender).

  Why (thesis scenario, 2400 s, seed 1): one first-visit anchor per robot and scene gives ~70
  loop closures, all early, and a triangle only where the election happened to orient three
  pairs cyclically (with 2 Byzantines 15 of ~36 honest ones were validated; secured RMSE
  ~0.6-0.8 m). New anchors per visit put constraints late in the run too; pairing the 3 latest
  anchors of both robots and measuring both orientations make every three honest robots that
  met pairwise at a scene close a triangle (seed 1: ~1070 proposals, ~950 validated with no
  Byzantine; with 2 Byzantines ~390 validated and the Byzantines run out of balance).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from contracts import elect_sender
from contracts.election import Edge
from contracts.proposal import Vertex
from contracts.se2 import Matrix3, Pose2, se2_between, se2_compose, wrap_angle
from node.messages import GroundTruth, KeyframeMsg, LoopClosureMeasurement, SceneObservation
from simulator.odometry import ZERO_COVARIANCE, Alphas, sample_odometry
from simulator.scenario import Scenario
from simulator.world import VECTOR_PAIRS_FROM, pair_distances2


@dataclass(slots=True)
class RobotFrontEnd:
    """Keyframe and scene state of one robot."""

    robot: int
    rng: np.random.Generator
    keyframe: int = -1
    odometer_at_kf: float = 0.0
    turned_at_kf: float = 0.0
    true_at_kf: Pose2 = (0.0, 0.0, 0.0)
    pose: Pose2 = (0.0, 0.0, 0.0)
    true_poses: list[Pose2] = field(default_factory=list)
    odom_poses: list[Pose2] = field(default_factory=list)
    keyframes: list[KeyframeMsg] = field(default_factory=list)  # as published: the log
    visits: dict[int, tuple[int, float]] = field(default_factory=dict)
    anchors: dict[int, list[int]] = field(default_factory=dict)


class FrontEnd:
    """The front ends of all robots plus the swarm-level rendezvous bookkeeping."""

    def __init__(
        self,
        scenario: Scenario,
        odometry_rngs: Sequence[np.random.Generator],
        lc_rng: np.random.Generator,
    ) -> None:
        self.scenario = scenario
        self.robots = [RobotFrontEnd(i, rng) for i, rng in enumerate(odometry_rngs)]
        self.lc_rng = lc_rng
        self.alphas: Alphas = scenario.odometry_alphas
        self._scene_xy = [(s.x, s.y) for s in scenario.scenes]
        self._radius2 = scenario.scene_radius**2
        st, sr = scenario.lc_sigma_translation, scenario.lc_sigma_rotation
        self.lc_covariance: Matrix3 = (st * st, 0.0, 0.0, 0.0, st * st, 0.0, 0.0, 0.0, sr * sr)
        self.edges: list[list[Edge]] = [[] for _ in scenario.scenes]
        self._measured: set[tuple[int, Vertex, Vertex]] = set()
        self.loop_closures: list[LoopClosureMeasurement] = []

    # -- keyframes -----------------------------------------------------------------------------

    def keyframe_due(self, i: int, odometer: float, turned: float) -> bool:
        """Whether robot ``i`` has driven or turned enough for a new keyframe."""
        fe = self.robots[i]
        sc = self.scenario
        return (
            odometer - fe.odometer_at_kf >= sc.keyframe_distance - 1e-9
            or turned - fe.turned_at_kf >= sc.keyframe_angle - 1e-9
        )

    def take_keyframe(
        self, i: int, t: float, true_pose: Pose2, odometer: float, turned: float
    ) -> list[KeyframeMsg | GroundTruth | SceneObservation]:
        """Take a keyframe of robot ``i`` at true pose ``true_pose``; return its messages.

        Order: ``KeyframeMsg``, its ``GroundTruth``, then any ``SceneObservation`` of a visit
        that this keyframe ends (scenes in scenario order).
        """
        fe = self.robots[i]
        fe.keyframe += 1
        if fe.keyframe == 0:
            odometry: Pose2 = (0.0, 0.0, 0.0)
            covariance = ZERO_COVARIANCE
            fe.pose = (0.0, 0.0, 0.0)
        else:
            truth = se2_between(fe.true_at_kf, true_pose)
            odometry, covariance = sample_odometry(truth, self.alphas, fe.rng)
            fe.pose = se2_compose(fe.pose, odometry)
        fe.true_at_kf = true_pose
        fe.odometer_at_kf = odometer
        fe.turned_at_kf = turned
        fe.true_poses.append(true_pose)
        fe.odom_poses.append(fe.pose)
        k = fe.keyframe
        keyframe = KeyframeMsg(i, k, t, fe.pose, odometry, covariance)
        fe.keyframes.append(keyframe)
        out: list[KeyframeMsg | GroundTruth | SceneObservation] = [
            keyframe,
            GroundTruth(t, i, true_pose, k),
        ]
        out.extend(self._observe_scenes(fe, t, true_pose))
        return out

    def _observe_scenes(
        self, fe: RobotFrontEnd, t: float, true_pose: Pose2
    ) -> list[SceneObservation]:
        out: list[SceneObservation] = []
        x, y, _ = true_pose
        reanchor = self.scenario.reanchor_per_visit
        for s, (cx, cy) in enumerate(self._scene_xy):
            if not reanchor and s in fe.anchors:
                continue
            d2 = (x - cx) ** 2 + (y - cy) ** 2
            visit = fe.visits.get(s)
            if d2 <= self._radius2:
                if visit is None or d2 < visit[1]:
                    fe.visits[s] = (fe.keyframe, d2)
            elif visit is not None:
                del fe.visits[s]
                kept = fe.anchors.setdefault(s, [])
                kept.append(visit[0])
                del kept[: -self.scenario.anchors_per_scene]
                spec = self.scenario.scenes[s]
                out.append(SceneObservation(fe.robot, visit[0], t, spec.name, spec.descriptor))
        return out

    # -- rendezvous ----------------------------------------------------------------------------

    def rendezvous(
        self, t: float, pairs: Sequence[tuple[int, int]]
    ) -> list[LoopClosureMeasurement]:
        """Measure the loop closures due for the robot ``pairs`` in range (sorted ``i < j``)."""
        out: list[LoopClosureMeasurement] = []
        for i, j in pairs:
            anchors_i, anchors_j = self.robots[i].anchors, self.robots[j].anchors
            if not anchors_i or not anchors_j:
                continue
            for s in sorted(anchors_i.keys() & anchors_j.keys()):
                for ki in anchors_i[s]:
                    for kj in anchors_j[s]:
                        vi: Vertex = (i, ki)
                        vj: Vertex = (j, kj)
                        key = (s, vi, vj)
                        if key in self._measured:
                            continue
                        self._measured.add(key)
                        tail, head = elect_sender(vi, vj, self.edges[s])
                        orientations = [(tail, head)]
                        if self.scenario.mutual_loop_closures:
                            orientations.append((head, tail))
                        for tail, head in orientations:
                            self.edges[s].append((tail, head))
                            msg = self._measure(t, s, tail, head)
                            self.loop_closures.append(msg)
                            out.append(msg)
        return out

    def _measure(self, t: float, s: int, tail: Vertex, head: Vertex) -> LoopClosureMeasurement:
        sc = self.scenario
        sender, receiver = self.robots[tail[0]], self.robots[head[0]]
        truth = se2_between(sender.true_poses[tail[1]], receiver.true_poses[head[1]])
        nx, ny, nt = self.lc_rng.standard_normal(3)
        noise = (
            sc.lc_sigma_translation * float(nx),
            sc.lc_sigma_translation * float(ny),
            sc.lc_sigma_rotation * float(nt),
        )
        transform = se2_compose(truth, noise)
        spec = sc.scenes[s]
        return LoopClosureMeasurement(
            t=t,
            scene=spec.name,
            sender=tail[0],
            sender_keyframe=tail[1],
            receiver=head[0],
            receiver_keyframe=head[1],
            transform=(transform[0], transform[1], wrap_angle(transform[2])),
            covariance=self.lc_covariance,
            sender_pose=sender.odom_poses[tail[1]],
            receiver_pose=receiver.odom_poses[head[1]],
            descriptor=spec.descriptor,
        )


def in_range_pairs(
    xs: Sequence[float], ys: Sequence[float], comm_range: float
) -> list[tuple[int, int]]:
    """Sorted pairs ``(i, j)``, ``i < j``, of robots within ``comm_range`` of each other.

    Large swarms compare all pairs at once with numpy (the same float operations, so the same
    pairs as the loop)."""
    r2 = comm_range * comm_range
    n = len(xs)
    if n >= VECTOR_PAIRS_FROM:
        rows, cols = np.nonzero(np.triu(pair_distances2(xs, ys) <= r2, k=1))
        return list(zip(rows.tolist(), cols.tolist(), strict=True))
    out = []
    for i in range(n):
        xi, yi = xs[i], ys[i]
        for j in range(i + 1, n):
            dx, dy = xs[j] - xi, ys[j] - yi
            if dx * dx + dy * dy <= r2:
                out.append((i, j))
    return out
