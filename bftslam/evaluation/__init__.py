"""Evaluation: APE with one joint Umeyama alignment, file exports (TUM, g2o, JSON, CSV), plots.

``ape`` is numpy only; ``export`` needs the pose-graph value types; ``plots`` imports
matplotlib (import it explicitly).
"""

from bftslam.evaluation.ape import (
    ApeResult,
    ApeStats,
    align_poses,
    ape,
    matched_keyframes,
    umeyama_se2,
)

__all__ = ["ApeResult", "ApeStats", "align_poses", "ape", "matched_keyframes", "umeyama_se2"]
