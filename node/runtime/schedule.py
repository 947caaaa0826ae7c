"""When each periodic job of a node is due, on the simulator's clock (simulated seconds).

Pure bookkeeping: ``Schedule.due(now)`` says which jobs run at this tick and moves their next
times on by their ``NodeConfig`` intervals; ``NodeRuntime._tick`` runs them. Every job is due
at the first tick. A full status replaces the ordinary one it coincides with and restarts the
ordinary status interval.
"""

from __future__ import annotations

from dataclasses import dataclass

from node.runtime.config import NodeConfig


@dataclass(frozen=True, slots=True)
class DueJobs:
    """The periodic jobs of one tick (``status``: ``None``, or whether the status is full)."""

    sign_chunks: bool
    announce_head: bool
    status: bool | None
    optimise: bool


@dataclass
class Schedule:
    """Next due time of each periodic job."""

    config: NodeConfig
    next_head: float = 0.0
    next_status: float = 0.0
    next_full_status: float = 0.0
    next_pgo: float = 0.0
    next_posegraph: float = 0.0

    def due(self, now: float) -> DueJobs:
        """The jobs due at ``now``; their next times move on."""
        c = self.config
        sign_chunks = now >= self.next_posegraph
        if sign_chunks:
            self.next_posegraph = now + c.posegraph_interval_s
        announce_head = now >= self.next_head
        if announce_head:
            self.next_head = now + c.head_interval_s
        status: bool | None = None
        if now >= self.next_full_status:
            self.next_full_status = now + c.full_status_interval_s
            self.next_status = now + c.status_interval_s
            status = True
        elif now >= self.next_status:
            self.next_status = now + c.status_interval_s
            status = False
        optimise = now >= self.next_pgo
        if optimise:
            self.next_pgo = now + c.pgo_interval_s
        return DueJobs(sign_chunks, announce_head, status, optimise)
