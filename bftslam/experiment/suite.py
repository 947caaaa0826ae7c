"""Experiment suites: TOML files that expand into a grid of seeded in-process runs.

A suite file (``bftslam/experiment/suites/<name>.toml``, or any path) holds::

    name = "thesis"
    description = "..."
    seeds = 5                      # default seed count (seeds 1..N); --seeds overrides

    [[study]]                      # one or more; every list is a grid axis
    name = "byzantine"
    scenario = "thesis"            # shipped scenario name or a path relative to the suite
    duration_s = 2400.0            # optional: the scenario's duration
    robots = [8]                   # optional: > scenario robots tiles the arena
    byzantine = [0, 1, 2, 3, 4, 5] # counts (the last ids are Byzantine) ...
    byzantine_share = [0.25]       # ... or shares of the robots (one of the two)
    attacks = ["constant:9"]       # node attack specs; a count of 0 runs once, honest
    modes = ["deadreckoning", "unsecured", "gnc", "contract-only", "secured"]  # default: all
    security_threshold = [1]
    initial_loop_closures = false  # thesis option: artificial LC honest robot -> robot 0
    scenario_overrides = { comm_range = 5.0 }
    faults = "faults/partition.toml"  # optional: a [[fault]] file relative to the suite, or
                                      # an inline array [{t = 200.0, action = "kill", ...}]

A study may replay a real 2D pose graph instead of simulating (``bftslam.experiment.dataset``):
``dataset = "city10000"`` (shipped with gtsam) or a g2o/TORO file relative to the suite, with
``ground_truth = "FILE"`` (required for a file); ``robots`` splits it by time, ``byzantine``,
``attacks`` (measurement attacks), ``modes`` and ``security_threshold`` apply as above;
``scenario``, ``duration_s``, ``scenario_overrides``, ``faults`` and
``initial_loop_closures`` do not.

Modes share one simulation per grid point: the node runtime's ledger never depends on its
mode, so the observer node's map is optimised once per mode at the end of the run
(``NodeRuntime.optimise_map``), which equals what a node started in that mode would publish
(tested). ``deadreckoning`` is the robots' own odometry from their true initial poses.

Every problem in a suite file raises ``SuiteError`` with a one-line message naming the file and
the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bftslam.run_config import last_ids
from node.attacks import AttackError, parse_attack
from simulator.errors import ScenarioError
from simulator.faults import FaultError, FaultSchedule, faults_from_list, load_faults
from simulator.scenario import Scenario, load_scenario, read_toml
from simulator.tiling import tiled_scenario

SUITES_DIR = Path(__file__).parent / "suites"
EVALUATED_MODES = ("deadreckoning", "unsecured", "gnc", "contract-only", "secured")
"""Modes an experiment can evaluate (the node modes plus the dead-reckoning baseline); a study
without a ``modes`` key scores every one."""

_STUDY_KEYS = {
    "name",
    "scenario",
    "duration_s",
    "robots",
    "byzantine",
    "byzantine_share",
    "attacks",
    "modes",
    "security_threshold",
    "initial_loop_closures",
    "scenario_overrides",
    "seeds",
    "faults",
    "dataset",
    "ground_truth",
}
_SIMULATION_KEYS = {"scenario", "duration_s", "scenario_overrides", "faults"}
_SUITE_KEYS = {"name", "description", "seeds", "study"}


class SuiteError(ValueError):
    """A suite file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class DatasetSource:
    """A pose-graph dataset to replay: a shipped name (``city10000``) or a g2o/TORO file, and
    its ground truth (``None``: the shipped one)."""

    graph: str
    ground_truth: str | None = None

    @property
    def name(self) -> str:
        """The dataset's short name."""
        return Path(self.graph).stem if "/" in self.graph or "." in self.graph else self.graph

    def describe(self) -> dict[str, Any]:
        """As JSON."""
        return {"graph": self.graph, "ground_truth": self.ground_truth}


@dataclass(frozen=True)
class RunSpec:
    """One in-process simulation of a suite (evaluated in every mode of ``modes``).

    ``byzantine`` robots are the last ids ``robots - byzantine .. robots - 1``; ``attack`` is
    ``"none"`` when there are none.
    """

    suite: str
    study: str
    scenario: Scenario
    robots: int
    byzantine: int
    attack: str
    seed: int
    modes: tuple[str, ...]
    security_threshold: int = 1
    initial_loop_closures: bool = False
    duration_s: float = 2400.0
    faults: FaultSchedule | None = None
    dataset: DatasetSource | None = None

    @property
    def run_id(self) -> str:
        """A file-name-safe identifier, unique within a suite."""
        attack = self.attack.replace(":", "").replace(".", "p")
        lc = "-ilc" if self.initial_loop_closures else ""
        return (
            f"{self.study}-n{self.robots}-b{self.byzantine}-{attack}"
            f"-t{self.security_threshold}{lc}-s{self.seed}"
        )

    @property
    def byzantine_ids(self) -> tuple[int, ...]:
        """The Byzantine robot ids."""
        return last_ids(self.robots, self.byzantine)

    def describe(self) -> dict[str, Any]:
        """The spec as JSON (the scenario by name)."""
        return (
            {
                "suite": self.suite,
                "study": self.study,
                "scenario": self.scenario.name,
                "robots": self.robots,
                "byzantine": self.byzantine,
                "byzantine_ids": list(self.byzantine_ids),
                "attack": self.attack,
                "seed": self.seed,
                "modes": list(self.modes),
                "security_threshold": self.security_threshold,
                "initial_loop_closures": self.initial_loop_closures,
                "duration_s": self.duration_s,
            }
            | ({"faults": self.faults.describe()} if self.faults else {})
            | (
                {"scenario": self.dataset.name, "dataset": self.dataset.describe()}
                if self.dataset
                else {}
            )
        )


@dataclass(frozen=True)
class Study:
    """One ``[[study]]`` table: the grid axes of a group of runs."""

    name: str
    scenario: Scenario
    duration_s: float
    robots: tuple[int, ...]
    byzantine: tuple[int, ...] = ()
    byzantine_share: tuple[float, ...] = ()
    attacks: tuple[str, ...] = ("constant:9",)
    modes: tuple[str, ...] = EVALUATED_MODES
    security_threshold: tuple[int, ...] = (1,)
    initial_loop_closures: bool = False
    seeds: int | None = None
    faults: FaultSchedule | None = None
    dataset: DatasetSource | None = None

    def byzantine_counts(self, robots: int) -> list[int]:
        """Byzantine counts of this study for a swarm of ``robots``."""
        counts = list(self.byzantine)
        counts += [round(share * robots) for share in self.byzantine_share]
        return sorted(set(counts))


@dataclass(frozen=True)
class Suite:
    """A named list of studies."""

    name: str
    description: str
    seeds: int
    studies: tuple[Study, ...] = field(default_factory=tuple)
    path: Path | None = None

    def runs(
        self, seeds: int | None = None, initial_loop_closures: bool | None = None
    ) -> list[RunSpec]:
        """Expand the grid; ``seeds`` (1..N) and ``initial_loop_closures`` override the file."""
        out: list[RunSpec] = []
        for study in self.studies:
            n_seeds = seeds if seeds is not None else (study.seeds or self.seeds)
            ilc = (
                study.initial_loop_closures
                if initial_loop_closures is None
                else initial_loop_closures
            )
            for robots in study.robots:
                scenario = (
                    study.scenario if study.dataset else tiled_scenario(study.scenario, robots)
                )
                for byzantine in study.byzantine_counts(robots):
                    for attack in study.attacks if byzantine else ("none",):
                        for threshold in study.security_threshold:
                            for seed in range(1, n_seeds + 1):
                                out.append(
                                    RunSpec(
                                        suite=self.name,
                                        study=study.name,
                                        scenario=scenario,
                                        robots=robots,
                                        byzantine=byzantine,
                                        attack=attack,
                                        seed=seed,
                                        modes=study.modes,
                                        security_threshold=threshold,
                                        initial_loop_closures=ilc,
                                        duration_s=study.duration_s,
                                        faults=study.faults,
                                        dataset=study.dataset,
                                    )
                                )
        return out


def suite_names() -> list[str]:
    """Names of the suites shipped with bftslam."""
    return sorted(p.stem for p in SUITES_DIR.glob("*.toml"))


def load_suite(name_or_path: str | Path) -> Suite:
    """Load a shipped suite by name (``thesis``, ``collusion``, ``scale``) or a TOML file."""
    p = Path(name_or_path)
    if not p.exists() and p.suffix == "" and (SUITES_DIR / f"{p}.toml").exists():
        p = SUITES_DIR / f"{p}.toml"
    if not p.exists():
        known = ", ".join(suite_names())
        raise SuiteError(f"{p}: no such suite file (shipped suites: {known})")
    return suite_from_dict(read_toml(p, SuiteError), p)


def suite_from_dict(data: dict[str, Any], path: Path) -> Suite:
    """Validate a parsed suite; raise ``SuiteError`` naming ``path`` and the key."""
    unknown = set(data) - _SUITE_KEYS
    if unknown:
        raise SuiteError(f"{path}: unknown key {sorted(unknown)[0]!r}")
    name = _string(data, "name", path, default=path.stem)
    seeds = _positive_int(data.get("seeds", 1), "seeds", path)
    tables = data.get("study")
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise SuiteError(f"{path}: needs at least one [[study]] table")
    studies = tuple(_study(t, i, path) for i, t in enumerate(tables))
    names = [s.name for s in studies]
    if len(set(names)) != len(names):
        raise SuiteError(f"{path}: study names must be unique")
    description = _string(data, "description", path, default="")
    return Suite(name, description, seeds, studies, path)


def _study(table: dict[str, Any], index: int, path: Path) -> Study:
    where = f"{path}: study {index}"
    unknown = set(table) - _STUDY_KEYS
    if unknown:
        raise SuiteError(f"{where}: unknown key {sorted(unknown)[0]!r}")
    name = _string(table, "name", path, default=f"study{index}")
    where = f"{path}: study {name!r}"
    dataset = _dataset(table, path, where)
    scenario = _scenario(table, path, where)
    duration = table.get("duration_s", scenario.duration_s)
    if isinstance(duration, bool) or not isinstance(duration, int | float) or not duration > 0:
        raise SuiteError(f"{where}: key 'duration_s' must be a number > 0")
    robots = tuple(_int_list(table, "robots", where, default=[scenario.n_robots], minimum=1))
    byzantine = tuple(_int_list(table, "byzantine", where, default=[], minimum=0))
    shares = table.get("byzantine_share", [])
    if not isinstance(shares, list) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) and 0 <= v < 1 for v in shares
    ):
        raise SuiteError(f"{where}: key 'byzantine_share' must be a list of numbers in [0, 1)")
    if not byzantine and not shares:
        byzantine = (0,)
    if dataset is not None and any(n < 2 for n in robots):
        raise SuiteError(f"{where}: key 'robots': a dataset splits into 2 robots or more")
    for n in robots:
        if any(b >= n for b in byzantine):
            raise SuiteError(f"{where}: a Byzantine count must be below the robot count {n}")
    attacks = tuple(_str_list(table, "attacks", where, default=["constant:9"]))
    for spec in attacks:
        try:
            parse_attack(spec, group=(0, 1))  # a collusion group is filled in per run
        except AttackError as exc:
            raise SuiteError(f"{where}: key 'attacks': {exc}") from None
    modes = tuple(_str_list(table, "modes", where, default=list(EVALUATED_MODES)))
    bad = [m for m in modes if m not in EVALUATED_MODES]
    if bad or not modes:
        raise SuiteError(f"{where}: key 'modes' must list some of {', '.join(EVALUATED_MODES)}")
    thresholds = tuple(_int_list(table, "security_threshold", where, default=[1], minimum=1))
    ilc = table.get("initial_loop_closures", False)
    if not isinstance(ilc, bool):
        raise SuiteError(f"{where}: key 'initial_loop_closures' must be true or false")
    seeds = table.get("seeds")
    faults = _faults(table, path, where, robots)
    return Study(
        name=name,
        scenario=scenario,
        duration_s=float(duration),
        robots=robots,
        byzantine=byzantine,
        byzantine_share=tuple(float(v) for v in shares),
        attacks=attacks,
        modes=modes,
        security_threshold=thresholds,
        initial_loop_closures=ilc,
        seeds=None if seeds is None else _positive_int(seeds, "seeds", path),
        faults=faults,
        dataset=dataset,
    )


def _dataset(table: dict[str, Any], path: Path, where: str) -> DatasetSource | None:
    """The study's dataset (a shipped name or a file relative to the suite), if any."""
    from bftslam.experiment.dataset import MEASUREMENT_ATTACKS, SHIPPED

    ref = table.get("dataset")
    truth = table.get("ground_truth")
    if ref is None:
        if truth is not None:
            raise SuiteError(f"{where}: key 'ground_truth' needs a 'dataset'")
        return None
    if not isinstance(ref, str) or not ref:
        raise SuiteError(f"{where}: key 'dataset' must be a shipped name or a file path")
    if truth is not None and not isinstance(truth, str):
        raise SuiteError(f"{where}: key 'ground_truth' must be a file path")
    clash = sorted(_SIMULATION_KEYS & set(table))
    if clash:
        raise SuiteError(f"{where}: key {clash[0]!r} does not apply to a dataset replay")
    for spec in table.get("attacks", []):
        if isinstance(spec, str) and spec.partition(":")[0] not in MEASUREMENT_ATTACKS:
            raise SuiteError(
                f"{where}: key 'attacks': {spec!r} needs a chain; a dataset replay takes "
                f"measurement attacks ({', '.join(MEASUREMENT_ATTACKS)})"
            )
    if ref in SHIPPED and truth is None:
        return DatasetSource(ref)
    graph = path.parent / ref
    if not graph.is_file():
        raise SuiteError(f"{where}: key 'dataset': {graph}: no such file (shipped: city10000)")
    if truth is None:
        raise SuiteError(f"{where}: key 'ground_truth' is required for a dataset file")
    truth_path = path.parent / truth
    if not truth_path.is_file():
        raise SuiteError(f"{where}: key 'ground_truth': {truth_path}: no such file")
    return DatasetSource(str(graph.resolve()), str(truth_path.resolve()))


def _faults(
    table: dict[str, Any], path: Path, where: str, robots: tuple[int, ...]
) -> FaultSchedule | None:
    """The study's fault schedule (a file relative to the suite, or an inline array)."""
    ref = table.get("faults")
    if ref is None:
        return None
    try:
        if isinstance(ref, str):
            schedule = load_faults(path.parent / ref)
        elif isinstance(ref, list):
            schedule = faults_from_list(ref, f"{where} faults")
        else:
            raise SuiteError(f"{where}: key 'faults' must be a file path or an array of tables")
        for n in robots:
            schedule.check(n)
    except FaultError as exc:
        raise SuiteError(f"{where}: key 'faults': {exc}") from None
    return schedule


def _scenario(table: dict[str, Any], path: Path, where: str) -> Scenario:
    ref = table.get("scenario", "thesis")
    if not isinstance(ref, str):
        raise SuiteError(f"{where}: key 'scenario' must be a scenario name or path")
    candidate = path.parent / ref
    try:
        scenario = load_scenario(candidate if candidate.suffix == ".toml" else ref)
    except ScenarioError as exc:
        raise SuiteError(f"{where}: key 'scenario': {exc}") from None
    overrides = table.get("scenario_overrides", {})
    if not isinstance(overrides, dict):
        raise SuiteError(f"{where}: key 'scenario_overrides' must be a table")
    if overrides:
        from simulator.scenario import scenario_from_dict

        merged = {
            k: v for k, v in _scenario_as_toml(scenario).items() if k not in overrides
        } | overrides
        try:
            scenario = scenario_from_dict(merged, f"{where} scenario_overrides")
        except ScenarioError as exc:
            raise SuiteError(str(exc)) from None
    return scenario


def _scenario_as_toml(scenario: Scenario) -> dict[str, Any]:
    """The scenario's fields in the TOML shapes ``scenario_from_dict`` parses."""
    from dataclasses import fields

    out: dict[str, Any] = {}
    for f in fields(scenario):
        value = getattr(scenario, f.name)
        if f.name == "scenes":
            value = [
                {"name": s.name, "x": s.x, "y": s.y, "descriptor": s.descriptor} for s in value
            ]
        elif isinstance(value, tuple):
            value = [list(v) if isinstance(v, tuple) else v for v in value]
        out[f.name] = value
    return out


def _string(data: dict[str, Any], key: str, path: Path, default: str) -> str:
    value = data.get(key, default)
    if not isinstance(value, str) or (key == "name" and not value.strip()):
        raise SuiteError(f"{path}: key {key!r} must be a non-empty string")
    return value


def _positive_int(value: Any, key: str, path: Path) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SuiteError(f"{path}: key {key!r} must be an integer >= 1")
    return value


def _int_list(
    table: dict[str, Any], key: str, where: str, default: list[int], minimum: int
) -> list[int]:
    value = table.get(key, default)
    if not isinstance(value, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) and v >= minimum for v in value
    ):
        raise SuiteError(f"{where}: key {key!r} must be a list of integers >= {minimum}")
    return list(value)


def _str_list(table: dict[str, Any], key: str, where: str, default: list[str]) -> list[str]:
    value = table.get(key, default)
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise SuiteError(f"{where}: key {key!r} must be a list of strings")
    return list(value)


def with_duration(spec: RunSpec, duration_s: float) -> RunSpec:
    """``spec`` shortened or lengthened (for quick checks and tests)."""
    if not duration_s > 0 or not math.isfinite(duration_s):
        raise SuiteError(f"duration must be a finite number > 0, got {duration_s}")
    return replace(spec, duration_s=duration_s)
