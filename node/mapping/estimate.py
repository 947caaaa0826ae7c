"""The result of a pose-graph optimisation, as a value type without GTSAM.

``node.mapping.pgo`` and ``node.mapping.incremental`` produce it; the node runtime, the
evaluation and the experiments read it without loading GTSAM (``node.mapping.pgo`` re-exports
both names).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from contracts.se2 import Pose2

RobustMode = Literal["none", "gnc"]
"""``none``: Levenberg-Marquardt on Gaussian loop closures; ``gnc``: GNC-TLS robust ones."""


@dataclass(frozen=True, slots=True)
class MapEstimate:
    """Result of an optimisation.

    ``poses[robot][keyframe]`` is ``(x, y, theta)`` in the anchor frame (keyframe 0 of the anchor
    robot is the origin), or in the world frame of ``initial_poses`` when those were given.
    ``used_loop_closures`` and ``skipped_loop_closures`` are indices into the ``loop_closures``
    argument (skipped: an endpoint outside the graph's contiguous prefixes or outside the
    component). ``inlier_weights[i]`` is GNC's final weight (0 outlier .. 1 inlier) of loop
    closure ``i`` (1 for the known inliers the caller named); empty unless ``robust == "gnc"``.
    ``iterations`` is the LM iteration count (``None`` for GNC, whose GTSAM wrapper does not
    expose it). ``initial_error`` and ``final_error`` are the factor-graph errors
    ``0.5 * sum ||r||^2_Sigma`` before and after; with GNC, ``final_error`` weights each
    loop-closure term by its inlier weight.

    ``converged`` is false when the solver visibly failed: LM stopped after 0 iterations from a
    non-zero error (every step rejected, e.g. on a degenerate covariance), ran out of iterations,
    or the error grew or is not finite. ``rejected_loop_closures[i]`` says why loop closure
    ``i`` was left out for its covariance (``covariance_invalid``, ``covariance_too_loose``;
    ``node.mapping.covariance``; those are also in ``skipped_loop_closures``), and
    ``covariance_adjustments`` counts the covariances clamped into the sensor model's bounds
    (``odometry_floored``, ``loop_closure_floored``, ...).
    """

    poses: dict[int, dict[int, Pose2]]
    included_robots: tuple[int, ...]
    excluded_robots: tuple[int, ...]
    anchor_robot: int | None
    robust: RobustMode
    used_loop_closures: tuple[int, ...]
    skipped_loop_closures: tuple[int, ...]
    inlier_weights: dict[int, float] = field(default_factory=dict)
    iterations: int | None = None
    initial_error: float = 0.0
    final_error: float = 0.0
    wall_time_s: float = 0.0
    converged: bool = True
    rejected_loop_closures: dict[int, str] = field(default_factory=dict)
    covariance_adjustments: dict[str, int] = field(default_factory=dict)

    def outliers(self, threshold: float = 0.5) -> tuple[int, ...]:
        """Indices of loop closures whose GNC weight is below ``threshold``."""
        return tuple(i for i, w in sorted(self.inlier_weights.items()) if w < threshold)
