"""Absolute pose error (APE / ATE) of a multi-robot map against ground truth, numpy only.

Alignment: the least-squares similarity of Umeyama, "Least-squares estimation of
transformation parameters between two point patterns", IEEE TPAMI 13(4), 1991, eqs. (34)-(43),
in 2-D; the same estimator as evo's ``geometry.umeyama_alignment`` (Grupp, evo, 2017) and the
ATE of Sturm et al., "A benchmark for the evaluation of RGB-D SLAM systems", IROS 2012, sec. V.

Poses are ``(x, y, theta)`` (``contracts.se2``); trajectories are
``dict[robot, dict[keyframe, Pose2]]``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from contracts.se2 import Pose2, wrap_angle

FloatArray = npt.NDArray[np.float64]
Trajectories = Mapping[int, Mapping[int, Pose2]]


def umeyama_se2(
    est_xy: npt.ArrayLike, gt_xy: npt.ArrayLike, with_scale: bool = False
) -> tuple[FloatArray, FloatArray, float]:
    """Similarity ``(R, t, s)`` minimising ``sum_i ||gt_i - (s R est_i + t)||^2``.

    ``est_xy`` and ``gt_xy``: shape ``(N, 2)``, row ``i`` of one matched to row ``i`` of the
    other, ``N >= 2``. Returns ``R`` (2, 2) with ``det R = +1``, ``t`` (2,), ``s`` (1.0 unless
    ``with_scale``). Umeyama 1991 with ``x = est``, ``y = gt``:

        mu_x, mu_y = means;  sigma_x^2 = 1/N sum ||x_i - mu_x||^2                   (34)-(35)
        Sigma_xy = 1/N sum (y_i - mu_y)(x_i - mu_x)^T = U D V^T  (SVD)               (38)
        S = diag(1, -1) if det(U) det(V) < 0 else I                                  (43)
        R = U S V^T                                                                  (40)
        t = mu_y - s R mu_x                                                          (41)
        s = tr(D S) / sigma_x^2                                                      (42)

    Raises ``ValueError`` on mismatched shapes, fewer than 2 points, or (with scale) points
    that all coincide.
    """
    x = np.asarray(est_xy, dtype=float)
    y = np.asarray(gt_xy, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2 or x.shape != y.shape:
        raise ValueError(f"expected two (N, 2) arrays, got {x.shape} and {y.shape}")
    n = x.shape[0]
    if n < 2:
        raise ValueError(f"Umeyama alignment needs at least 2 points, got {n}")
    mu_x = x.mean(axis=0)
    mu_y = y.mean(axis=0)
    xc = x - mu_x
    yc = y - mu_y
    sigma_x2 = float(np.sum(xc * xc)) / n
    cov = yc.T @ xc / n
    u, d, vt = np.linalg.svd(cov)
    s_mat = np.eye(2)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        s_mat[1, 1] = -1.0
    r = u @ s_mat @ vt
    if with_scale:
        if sigma_x2 <= 0.0:
            raise ValueError("scale is undefined: all estimated points coincide")
        scale = float(np.trace(np.diag(d) @ s_mat)) / sigma_x2
    else:
        scale = 1.0
    t = mu_y - scale * (r @ mu_x)
    return r, t, scale


def align_poses(
    poses: Trajectories, rotation: npt.ArrayLike, translation: npt.ArrayLike, scale: float = 1.0
) -> dict[int, dict[int, Pose2]]:
    """Apply ``p -> (s R p_xy + t, theta + atan2(R_10, R_00))`` to every pose.

    ``rotation`` (2, 2), ``translation`` (2,). Returns a new ``dict[robot, dict[kf, Pose2]]``.
    """
    r = np.asarray(rotation, dtype=float)
    t = np.asarray(translation, dtype=float)
    yaw = math.atan2(r[1, 0], r[0, 0])
    out: dict[int, dict[int, Pose2]] = {}
    for robot, kfs in poses.items():
        aligned: dict[int, Pose2] = {}
        for kf, (x, y, theta) in kfs.items():
            px = scale * (r[0, 0] * x + r[0, 1] * y) + t[0]
            py = scale * (r[1, 0] * x + r[1, 1] * y) + t[1]
            aligned[kf] = (float(px), float(py), wrap_angle(theta + yaw))
        out[robot] = aligned
    return out


@dataclass(frozen=True, slots=True)
class ApeStats:
    """Statistics of translation errors (metres) over ``count`` matched keyframes.

    ``std`` is the population standard deviation (``numpy.std``, as evo).
    """

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    count: int

    @classmethod
    def of(cls, errors: npt.ArrayLike) -> ApeStats:
        """Statistics of a 1-D array of errors; all NaN when empty."""
        e = np.asarray(errors, dtype=float).reshape(-1)
        if e.size == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, nan, 0)
        return cls(
            rmse=float(np.sqrt(np.mean(e * e))),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            std=float(np.std(e)),
            min=float(np.min(e)),
            max=float(np.max(e)),
            count=int(e.size),
        )

    def as_dict(self) -> dict[str, float | int]:
        """The statistics as a plain dict (for JSON / CSV tables)."""
        return {
            "rmse": self.rmse,
            "mean": self.mean,
            "median": self.median,
            "std": self.std,
            "min": self.min,
            "max": self.max,
            "count": self.count,
        }


@dataclass(frozen=True, slots=True)
class ApeResult:
    """APE of a multi-robot estimate after ONE joint alignment.

    ``stats`` over all matched keyframes, ``per_robot[robot]`` over that robot's; ``errors``
    holds every matched keyframe's translation error (metres); ``aligned`` the aligned estimate
    (matched keyframes only). ``rotation`` (2, 2), ``translation`` (2,), ``scale`` is the
    alignment ``gt ~ s R est + t``. ``unmatched_robots``: robots of ``gt`` with no matched
    keyframe (left out of the map, e.g. not connected).
    """

    stats: ApeStats
    per_robot: dict[int, ApeStats]
    errors: dict[int, dict[int, float]]
    aligned: dict[int, dict[int, Pose2]]
    rotation: FloatArray
    translation: FloatArray
    scale: float
    matched: int
    unmatched_robots: tuple[int, ...]

    @property
    def rmse(self) -> float:
        """Overall translation RMSE (metres)."""
        return self.stats.rmse


def matched_keyframes(est: Trajectories, gt: Trajectories) -> list[tuple[int, int]]:
    """``(robot, keyframe)`` present in both ``est`` and ``gt``, sorted."""
    return sorted(
        (robot, kf) for robot, kfs in est.items() if robot in gt for kf in kfs if kf in gt[robot]
    )


def ape(
    est: Trajectories, gt: Trajectories, with_scale: bool = False, align: bool = True
) -> ApeResult:
    """Translation APE of ``est`` against ``gt`` over the keyframes present in both.

    ``est`` and ``gt``: ``dict[robot, dict[keyframe, Pose2]]``, each in its own frame. ONE
    Umeyama alignment (``umeyama_se2``) is estimated from all matched keyframes of all robots
    jointly and applied to every robot; then ``e_i = ||p_gt,i - (s R p_est,i + t)||``.

    Never align per robot: a per-robot alignment absorbs each robot's rigid misplacement in the
    shared map (a robot rotated or shifted by a wrong loop closure would look perfect), i.e.
    exactly the inter-robot error a collaborative map must be judged on. Call ``ape`` on a
    single robot only to evaluate that robot's own trajectory.

    ``align=False`` compares in the given frames. Raises ``ValueError`` when fewer than 2
    keyframes match (with ``align``) or none (without).
    """
    pairs = matched_keyframes(est, gt)
    if not pairs or (align and len(pairs) < 2):
        raise ValueError(f"APE needs matched keyframes, got {len(pairs)}")
    est_xy = np.array([est[r][k][:2] for r, k in pairs], dtype=float)
    gt_xy = np.array([gt[r][k][:2] for r, k in pairs], dtype=float)
    if align:
        rot, trans, scale = umeyama_se2(est_xy, gt_xy, with_scale)
    else:
        rot, trans, scale = np.eye(2), np.zeros(2), 1.0
    aligned_xy = scale * est_xy @ rot.T + trans
    errs = np.linalg.norm(gt_xy - aligned_xy, axis=1)
    errors: dict[int, dict[int, float]] = {}
    for (robot, kf), e in zip(pairs, errs, strict=True):
        errors.setdefault(robot, {})[kf] = float(e)
    matched_est = {r: {k: est[r][k] for k in kfs} for r, kfs in errors.items()}
    return ApeResult(
        stats=ApeStats.of(errs),
        per_robot={r: ApeStats.of(list(kfs.values())) for r, kfs in sorted(errors.items())},
        errors=errors,
        aligned=align_poses(matched_est, rot, trans, scale),
        rotation=rot,
        translation=trans,
        scale=scale,
        matched=len(pairs),
        unmatched_robots=tuple(sorted(r for r in gt if r not in errors)),
    )
