"""The back end: pose-graph value types, batch PGO (GTSAM LM / GNC-TLS) and iSAM2.

``node.mapping.pose_graph`` has no GTSAM dependency; ``pgo`` and ``incremental`` are the only
modules importing ``gtsam``; import them explicitly (``from node.mapping.pgo import
optimise``) so that importing the value types stays cheap.
"""

from node.mapping.pose_graph import (
    DEFAULT_ODOMETRY_COVARIANCE,
    LoopClosureEdge,
    OdometryEdge,
    PoseGraph,
    is_covariance,
)

__all__ = [
    "DEFAULT_ODOMETRY_COVARIANCE",
    "LoopClosureEdge",
    "OdometryEdge",
    "PoseGraph",
    "is_covariance",
]
