"""The public Python API: Byzantine swarms for your own integration tests.

::

    from bftslam.api import Swarm

    run = Swarm(robots=4, byzantine=1, attack="constant:9", duration_s=120.0).in_process()
    assert run.reputations()[3] == 0  # robot 3, the last id, is the Byzantine one
    print(run.heads()[0], run.summary.ape.rmse)

``Swarm`` describes a run: the scenario, how many robots, how many of them Byzantine (the last
ids) with which attack (``node.attacks``), the mode, the seed, the simulated duration and the
faults (``simulator.faults``). It runs two ways, with the same genesis and node settings:

- ``Swarm.in_process()``: the whole swarm in this process on an in-memory bus, with no sockets
  and no wall clock; bit-reproducible for a seed (``bftslam.inprocess``).
- ``Swarm.over_zenoh(out)``: as ``bftslam swarm`` does, one process per node and the
  simulator, all Zenoh clients of a router on a free loopback port (explicit endpoints, no
  multicast scouting), recorded into ``out/run.mcap`` and evaluated (``bftslam.swarm``).

Both return a ``SwarmRun``: every node's head, ledger (``node.ledger.Ledger``), the contract's
reputations, each node's last map and estimate document, and the run's evaluation: the typed
``RunSummary`` of ``summary.json`` (``runfiles.summary``, built by ``bftslam.evaluation.run``).
The pytest plugin ``bftslam.pytest_plugin`` (registered as a ``pytest11`` entry point) gives
the fixtures ``bftslam_in_process`` and ``bftslam_over_zenoh``.

Errors: ``SwarmOptionsError`` for a description no swarm can run (a bad scenario, attack or
fault, a robot count outside 3..64), ``SwarmError`` for a process swarm that fails while
running; both are ``SwarmError``.
"""

from __future__ import annotations

import json
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

from bftslam.errors import SwarmError, SwarmOptionsError
from bftslam.evaluation.run import RunData, default_node, estimate_poses, evaluate, ingest
from bftslam.inprocess import InProcessResult, run_in_process
from bftslam.run_config import last_ids
from bftslam.swarm import SwarmOptions, check_options, node_argvs, run_swarm
from contracts.se2 import Pose2
from node.documents import Estimate, RunInfo
from node.errors import StoreError
from node.genesis import Genesis, load_genesis
from node.keys import Keys
from node.ledger import Ledger
from node.runtime import Mode
from node.store import BlockStore
from runfiles.recording import read_run
from runfiles.summary import RunSummary
from simulator.errors import ScenarioError
from simulator.faults import FaultSchedule, faults_from_list

__all__ = [
    "Head",
    "Map",
    "RunSummary",
    "Swarm",
    "SwarmError",
    "SwarmOptionsError",
    "SwarmRun",
]

Map = dict[int, dict[int, Pose2]]
"""A node's map: ``robot -> keyframe -> (x, y, theta)`` in its frame (metres, radians)."""

FaultTables = Sequence[Mapping[str, Any]]
"""Faults as the ``[[fault]]`` tables of a TOML file, e.g.
``[{"t": 30.0, "action": "kill", "robots": [1]}, {"t": 60.0, "action": "restart", ...}]``."""


class Head(NamedTuple):
    """A node's chain head: its height and block hash (hex)."""

    height: int
    hash: str


@dataclass(frozen=True)
class Swarm:
    """A run to start (see the module docstring). ``scenario`` is a shipped name (``demo``,
    ``thesis``, ...) or a TOML file; ``robots`` are laid out in its arena (``layout``);
    ``faults`` is a ``[[fault]]`` TOML file or its tables (default: the scenario's own)."""

    robots: int = 4
    byzantine: int = 0
    attack: str = "constant:9"
    mode: Mode = "secured"
    seed: int = 1
    duration_s: float = 120.0
    scenario: str | Path = "demo"
    layout: str = "tiled"
    faults: str | Path | FaultTables | None = None
    signer_limit: int | None = None
    pgo_interval_s: float | None = None
    """Simulated seconds between map optimisations (default 60, ``gnc`` 600)."""
    swarm: str = "swarm"
    """The key-space name (``bftslam/<swarm>/...``)."""

    def options(
        self, out: Path, speed: float = 20.0, faults_file: str | Path | None = None
    ) -> SwarmOptions:
        """The ``bftslam swarm`` flags of this run, output in ``out`` (``faults_file``: where
        faults given as tables were written; without it they are left out)."""
        faults = self.faults if isinstance(self.faults, str | Path) else faults_file
        return SwarmOptions(
            robots=self.robots,
            byzantine=self.byzantine,
            attack=self.attack,
            mode=self.mode,
            duration=self.duration_s,
            speed=speed,
            seed=self.seed,
            out=out,
            swarm=self.swarm,
            scenario=str(self.scenario),
            layout=self.layout,
            signer_limit=self.signer_limit,
            pgo_interval=self.pgo_interval_s,
            dashboard_port=None,
            faults=None if faults is None else str(faults),
        )

    def in_process(self) -> SwarmRun:
        """Run on the in-memory bus in this process; the summary evaluates the lowest honest
        robot's map. ``SwarmOptionsError``."""
        opts = self.options(Path("<in-process>"))
        check_options(opts)
        config = opts.run_config()
        if self.faults is not None and not isinstance(self.faults, str | Path):
            config = replace(config, faults=_fault_schedule(self.faults, self.robots))
        node_argvs(config, Path(), Path(), Path())  # the node settings a process would get
        data = RunData(path=Path(f"<in-process {self.swarm}>"))

        def tap(key: str, payload: bytes, t: float) -> None:
            if key.endswith(("/groundtruth", "/sensor")):
                ingest(data, key, round(t * 1e9), json.loads(payload))

        result = run_in_process(config, tap=tap)
        return _InProcessRun(self, result, _in_process_summary(opts, result, data))

    def over_zenoh(self, out: str | Path, speed: float = 20.0) -> SwarmRun:
        """Run one process per service over Zenoh on loopback at ``speed`` simulated seconds per
        wall second, everything in ``out`` (``run.mcap``, ``node<i>/``, ``logs/``,
        ``evaluation/``); ``SwarmOptionsError``, ``SwarmError``."""
        faults_file = None
        if self.faults is not None and not isinstance(self.faults, str | Path):
            _fault_schedule(self.faults, self.robots)
            faults_file = _write_faults(Path(out) / "faults.toml", self.faults)
        summary = run_swarm(self.options(Path(out), speed, faults_file))
        return _ProcessRun(self, Path(out), RunSummary.from_json(summary))


class SwarmRun(ABC):
    """A finished run: what each node holds at the end, and the run's summary."""

    def __init__(self, swarm: Swarm, genesis: Genesis, summary: RunSummary) -> None:
        self.swarm = swarm
        self.genesis = genesis
        self.summary = summary
        """The evaluation (``summary.json``): APE, coverage, loop closures, reputation, chain
        agreement and, with faults, the ``faults`` section."""

    @property
    def robots(self) -> tuple[int, ...]:
        """Every robot id."""
        return tuple(self.genesis.authority_ids)

    @property
    def byzantine(self) -> tuple[int, ...]:
        """The Byzantine robots (the last ``Swarm.byzantine`` ids)."""
        return last_ids(len(self.robots), self.swarm.byzantine)

    @property
    def honest(self) -> tuple[int, ...]:
        """The robots that are not Byzantine."""
        return tuple(r for r in self.robots if r not in self.byzantine)

    @abstractmethod
    def ledger(self, robot: int) -> Ledger:
        """Node ``robot``'s ledger at the end of the run (read-only use)."""

    def heads(self) -> dict[int, Head]:
        """Every node's chain head."""
        return {r: _head(self.ledger(r)) for r in self.robots}

    def reputations(self, robot: int | None = None) -> dict[int, int]:
        """The contract's reputation of every robot in node ``robot``'s ledger (default: the
        lowest honest robot)."""
        node = self.honest[0] if robot is None else robot
        return dict(self.ledger(node).state.contract.reputation)

    def map(self, robot: int) -> Map:
        """The last map node ``robot`` published (empty before its first optimisation)."""
        estimate = self.estimate(robot)
        return {} if estimate is None else estimate_poses(estimate)

    @abstractmethod
    def estimate(self, robot: int) -> Estimate | None:
        """The last estimate document node ``robot`` published (``None`` before its first)."""


class _InProcessRun(SwarmRun):
    def __init__(self, swarm: Swarm, result: InProcessResult, summary: RunSummary) -> None:
        super().__init__(swarm, result.genesis, summary)
        self.result = result

    def ledger(self, robot: int) -> Ledger:
        return self.result.nodes[robot].ledger

    def estimate(self, robot: int) -> Estimate | None:
        document = self.result.nodes[robot].latest_estimate_json
        return None if document is None else Estimate.from_json(document)


class _ProcessRun(SwarmRun):
    def __init__(self, swarm: Swarm, out: Path, summary: RunSummary) -> None:
        super().__init__(swarm, load_genesis(out / "genesis.json"), summary)
        self.out = out
        self._ledgers: dict[int, Ledger] = {}
        self._estimates: dict[int, Estimate] | None = None

    def ledger(self, robot: int) -> Ledger:
        if robot not in self._ledgers:
            path = self.out / f"node{robot}" / "ledger.sqlite"
            try:
                with BlockStore(path, self.genesis) as store:
                    self._ledgers[robot] = store.load_ledger()
            except StoreError as exc:
                raise SwarmError(f"node{robot}: {exc}") from exc
        return self._ledgers[robot]

    def estimate(self, robot: int) -> Estimate | None:
        if self._estimates is None:
            self._estimates = {}
            keys = Keys(self.swarm.swarm)
            for topic, _, record in read_run(self.out / "run.mcap"):
                parsed = keys.parse(topic)
                if parsed is not None and parsed[0] is not None and parsed[1] == "estimate":
                    self._estimates[parsed[0]] = Estimate.from_json(record)
        return self._estimates.get(robot)


def _head(ledger: Ledger) -> Head:
    head = ledger.head
    return Head(head.height, head.hash.hex())


def _in_process_summary(opts: SwarmOptions, result: InProcessResult, data: RunData) -> RunSummary:
    """The evaluation of an in-process run from the lowest honest robot's view, built as a
    recording of it would be (the nodes' final statuses and maps)."""
    byzantine = opts.byzantine_ids()
    data.run = RunInfo(
        swarm=opts.swarm,
        mode=opts.mode,
        robots=opts.robots,
        byzantine=byzantine,
        attack=opts.attack if byzantine else None,
        duration_s=result.duration_s,
        seed=opts.seed,
    )
    data.fault_report = result.faults
    nodes = result.nodes
    data.robots_seen |= set(nodes)
    data.last_status = {r: n.documents.status(full=False) for r, n in sorted(nodes.items())}
    observer = default_node(data)
    data.full_status[observer] = nodes[observer].documents.status(full=True)
    for robot, node in nodes.items():
        if node.latest_estimate_json is not None:
            data.estimates[robot] = Estimate.from_json(node.latest_estimate_json)
    return evaluate(data, observer).summary


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SwarmOptionsError(f"faults: {value} is not a finite number")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise SwarmOptionsError(f"faults: cannot write {value!r} into a [[fault]] table")


def _fault_schedule(tables: FaultTables, robots: int) -> FaultSchedule:
    """The schedule of ``tables`` for ``robots``; ``SwarmOptionsError``."""
    try:
        return faults_from_list([dict(t) for t in tables]).check(robots)
    except ScenarioError as exc:
        raise SwarmOptionsError(str(exc)) from exc


def _write_faults(path: Path, tables: FaultTables) -> Path:
    """Write ``tables`` as a ``[[fault]]`` TOML file."""
    lines = []
    for table in tables:
        lines.append("[[fault]]")
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
        lines.append("")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join(lines))
    except OSError as exc:
        raise SwarmOptionsError(f"{path}: cannot write the faults: {exc.strerror}") from exc
    return path
