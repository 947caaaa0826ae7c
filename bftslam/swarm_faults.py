"""Faults in a process swarm (``bftslam swarm --faults FILE``, ``simulator.faults``).

The launcher kills node processes (SIGKILL, an expected exit) and restarts them with the same
``--data`` directory when the simulator's clock reaches their times (``FaultRunner.step``); the
simulator applies partitions and drops to the proximity graph the nodes filter on (a drop
leaves each link out of the graph with the drop share, drawn every ``proximity_period_s``), and
puts the ``delay`` in force into that graph, for every node to hold what it receives from its
peers that long in simulated time (``node.ingress``). After a kill the launcher lists the
blocks in the node's store; after the run it checks the restarted node's ledger still holds
every one of them (``FaultRunner.lost_blocks``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from bftslam.errors import SwarmError, SwarmOptionsError
from node.errors import StoreError
from node.genesis import Genesis
from node.store import BlockStore
from simulator.errors import ScenarioError
from simulator.faults import FaultCursor, FaultSchedule, load_faults


class Processes(Protocol):
    """The part of ``bftslam.swarm.Supervisor`` the fault runner uses."""

    def kill(self, name: str) -> None:
        """SIGKILL child ``name`` on purpose."""
        ...

    def start(self, name: str, argv: list[str], append: bool = False) -> Any:
        """Start child ``name``."""
        ...


def load_fault_schedule(
    faults: str | None, scenario: str, robots: int, proximity_filter: bool
) -> FaultSchedule | None:
    """The run's schedule (the ``faults`` file, else the scenario's ``[[fault]]``), checked
    for ``robots`` and for what processes can do; ``None`` without faults; ``SwarmOptionsError``."""
    try:
        schedule = load_faults(faults if faults is not None else scenario)
        schedule.check(robots)
    except ScenarioError as exc:
        raise SwarmOptionsError(str(exc)) from exc
    if not schedule:
        return None
    if not proximity_filter and schedule.actions & {"partition", "drop"}:
        raise SwarmOptionsError(
            f"{schedule.source}: partition and drop faults act on the proximity graph, "
            "which --no-proximity-filter ignores"
        )
    return schedule


class FaultRunner:
    """The process swarm's driver of a ``FaultCursor``: carries out the kills and restarts of
    ``schedule`` and records every event as injected (partitions, drops, delays and heals are
    done by the simulator, exactly at their time)."""

    def __init__(
        self,
        schedule: FaultSchedule,
        processes: Processes,
        node_argv: Callable[[int], list[str]],
        data_dir: Callable[[int], Path],
        genesis: Genesis,
    ) -> None:
        self.cursor = FaultCursor(schedule)
        self.processes, self.node_argv, self.data_dir = processes, node_argv, data_dir
        self.genesis = genesis
        self.injected: list[dict[str, Any]] = []
        self._persisted: dict[int, set[bytes]] = {}
        self._checks: list[tuple[int, float, set[bytes]]] = []

    def step(self, sim_t: float, wall_s: float) -> None:
        """Carry out every event due by the simulator's time ``sim_t`` (``wall_s`` since start)."""
        for event in self.cursor.advance(sim_t):
            launcher = event.action in ("kill", "restart")
            done: dict[str, Any] = {
                **event.describe(),
                "t": sim_t if launcher else event.t,
                "planned_t": event.t,
                "wall_s": wall_s,
            }
            if event.action == "kill":
                for r in event.robots:
                    self.processes.kill(f"node{r}")
                    self._persisted[r] = self._stored(r)
                done["persisted_blocks"] = {str(r): len(self._persisted[r]) for r in event.robots}
            elif event.action == "restart":
                for r in event.robots:
                    self.processes.start(f"node{r}", self.node_argv(r), append=True)
                    self._checks.append((r, sim_t, self._persisted.get(r, set())))
                done["persisted_blocks"] = {
                    str(r): len(self._persisted.get(r, ())) for r in event.robots
                }
            self.injected.append(done)

    @property
    def down(self) -> frozenset[int]:
        """Robots killed and not restarted so far."""
        return self.cursor.state.down

    def sleep_s(self, sim_t: float, speed: float) -> float:
        """Wall seconds to sleep before looking again: short when a kill or restart is near."""
        due = [e.t for e in self.cursor.pending if e.action in ("kill", "restart")]
        if not due:
            return 0.25
        return min(0.25, max(0.02, (min(due) - sim_t) / speed))

    def _stored(self, robot: int) -> set[bytes]:
        path = self.data_dir(robot) / "ledger.sqlite"
        if not path.exists():
            return set()
        try:
            with BlockStore(path, self.genesis) as store:
                return {s.block.hash for s in store.iter_blocks()}
        except StoreError as exc:
            raise SwarmError(f"node{robot} after its kill: {exc}") from exc

    def lost_blocks(self) -> list[tuple[int, float, int]]:
        """After the run: ``(robot, restart time, persisted blocks its ledger lacks)``."""
        out = []
        for robot, t, hashes in self._checks:
            try:
                with BlockStore(self.data_dir(robot) / "ledger.sqlite", self.genesis) as store:
                    ledger = store.load_ledger()
            except StoreError as exc:
                raise SwarmError(f"node{robot} after the run: {exc}") from exc
            out.append((robot, t, sum(1 for h in hashes if ledger.block(h) is None)))
        return out

    def patch_summary(self, summary: dict[str, Any]) -> None:
        """Put ``lost_blocks`` into the summary's ``faults`` section (restarts and injected)."""
        section = summary.get("faults")
        if not isinstance(section, dict):
            return
        for robot, t, lost in self.lost_blocks():
            for entry in section.get("restarts", []):
                if entry.get("robot") == robot and entry.get("restarted_t") == t:
                    entry["persisted_blocks_lost"] = lost
            for event in section.get("injected", []):
                if event.get("action") == "restart" and event.get("t") == t:
                    event.setdefault("persisted_blocks_lost", {})[str(robot)] = lost
