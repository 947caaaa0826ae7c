"""What a node is asked to be: its mapping mode and the intervals of its periodic work.

``NodeConfig`` is frozen; the drivers build it from flags (``bftslam.commands.node``) or from a
swarm spec (``bftslam.inprocess``). Intervals are simulated seconds (``ClockTick.t``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from contracts.se2 import Pose2
from node.attacks import Attack
from node.errors import NodeError
from node.mapping.pose_graph import LoopClosureEdge

Mode = Literal["secured", "contract-only", "gnc", "unsecured"]
"""Which loop closures enter the node's map (``LocalMap.usable_loop_closures``) and how:

- ``secured`` (default): everything the contract knows. Validated loop closures are known
  inliers of GNC-TLS, pending ones are weighed by its robust kernel, refused ones and every
  proposal of a sender the contract flags are left out.
- ``contract-only``: the thesis's rule, only validated loop closures, plain least squares.
- ``gnc``: every proposal through GNC-TLS (Swarm-SLAM's robust back end), no contract.
- ``unsecured``: every proposal, plain least squares.
"""
MODES: tuple[Mode, ...] = ("secured", "contract-only", "gnc", "unsecured")
ROBUST_MODES: frozenset[str] = frozenset({"secured", "gnc"})
"""The modes that solve with GNC-TLS (the others with plain Levenberg-Marquardt)."""


@dataclass(frozen=True, slots=True)
class NodeConfig:
    """Behaviour of one node. Intervals are simulated seconds."""

    robot: int
    mode: Mode = "secured"
    attack: Attack | None = None
    seed: int = 0
    start_pose: Pose2 | None = None
    """The robot's starting pose in the world frame when it knows it (only world-frame attacks,
    ``constant-world`` and ``random-world``, read it; ``None``: its odometry frame)."""
    proximity_filter: bool = True
    head_interval_s: float = 1.0
    status_interval_s: float = 5.0
    full_status_interval_s: float = 60.0
    pgo_interval_s: float = 60.0
    pgo_on_finish: bool = True
    """Optimise once more at ``finish`` (experiments turn it off and optimise per mode)."""
    prior_loop_closures: tuple[LoopClosureEdge, ...] = ()
    """Loop closures added to every optimisation whatever the mode (the thesis's artificial
    initial loop closure between each honest robot and robot 0; none by default)."""
    posegraph_interval_s: float = 5.0
    relay_cooldown_s: float = 10.0
    max_mempool_push: int = 256
    max_clock_step_s: float = 600.0
    """Largest forward jump of the clock accepted after the first tick (simulated seconds): a
    far-future tick, even a sealed one, is dropped and the next honest tick goes on."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise NodeError(f"unknown mode {self.mode!r}; known: {', '.join(MODES)}")
