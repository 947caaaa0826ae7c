"""Result rows of an experiment: one per (run, mode), written as ``results.csv`` and
``results.json``.

Columns (``COLUMNS``): the run's coordinates (suite, study, mode, attack, byzantine count,
robots, security threshold, initial loop closures, seed), the observer's APE over the honest
robots of its map (``rmse``, ``mean``, ``max``; ``rmse_all`` over every robot it mapped),
coverage (share of honest keyframes in the map), the contract's loop-closure counts
(``proposed``, ``validated``, ``approved_share``, ``byzantine_validated`` and
``byzantine_validated_multi`` — validated Byzantine loop closures whose every triangle held two
or more Byzantine senders — and ``byzantine_validated_harmful`` — those whose transform is
off the truth by more than the contract's gate, ``..._not_chance`` those of them with a triangle
of one Byzantine sender), the median validation latency (s), summed
reputation of Byzantine and honest robots, whether heads and state roots agree, the wall time
of the simulation and of the whole run and its CPU time (s), and ``error`` (a failed run keeps
its coordinates and the one-line reason).
``results.json`` also holds ``security_levels`` (validated loop closures per level) per row.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from bftslam.experiment.suite import RunSpec
from runfiles.summary import RunSummary

COLUMNS = (
    "suite",
    "study",
    "mode",
    "attack",
    "byzantine",
    "robots",
    "threshold",
    "initial_loop_closures",
    "seed",
    "rmse",
    "mean",
    "max",
    "rmse_all",
    "coverage",
    "proposed",
    "validated",
    "approved_share",
    "byzantine_validated",
    "byzantine_validated_multi",
    "byzantine_validated_harmful",
    "byzantine_validated_harmful_not_chance",
    "latency_median",
    "byzantine_reputation",
    "honest_reputation",
    "heads_agree",
    "state_roots_agree",
    "sim_wall_s",
    "wall_s",
    "cpu_s",
    "error",
)


def coordinates(spec: RunSpec, mode: str) -> dict[str, Any]:
    """The identifying columns of ``spec`` evaluated as ``mode``."""
    return {
        "suite": spec.suite,
        "study": spec.study,
        "mode": mode,
        "attack": spec.attack,
        "byzantine": spec.byzantine,
        "robots": spec.robots,
        "threshold": spec.security_threshold,
        "initial_loop_closures": spec.initial_loop_closures,
        "seed": spec.seed,
    }


def row_of(
    spec: RunSpec,
    mode: str,
    summary: RunSummary,
    sim_wall_s: float,
    wall_s: float,
    cpu_s: float = 0.0,
) -> dict[str, Any]:
    """One result row from a mode's evaluation summary."""
    honest_ape = summary.ape_honest
    lcs = summary.loop_closures
    byzantine = set(spec.byzantine_ids)
    reputation = summary.reputation
    return coordinates(spec, mode) | {
        "rmse": honest_ape.rmse,
        "mean": honest_ape.mean,
        "max": honest_ape.max,
        "rmse_all": summary.ape.rmse,
        "coverage": summary.coverage.honest_keyframes_in_map,
        "proposed": lcs.proposed,
        "validated": lcs.validated,
        "approved_share": lcs.approved_share,
        "byzantine_validated": lcs.byzantine_validated,
        "byzantine_validated_multi": lcs.byzantine_validated_multi,
        "byzantine_validated_harmful": lcs.byzantine_validated_harmful,
        "byzantine_validated_harmful_not_chance": lcs.byzantine_validated_harmful_not_chance,
        "latency_median": lcs.latency_s.median,
        "byzantine_reputation": sum(v for r, v in reputation.items() if r in byzantine),
        "honest_reputation": sum(v for r, v in reputation.items() if r not in byzantine),
        "heads_agree": summary.chain.heads_agree,
        "state_roots_agree": summary.chain.state_roots_agree,
        "sim_wall_s": round(sim_wall_s, 3),
        "wall_s": round(wall_s, 3),
        "cpu_s": round(cpu_s, 3),
        "error": None,
        "security_levels": {str(k): v for k, v in summary.security_levels.items()},
    }


def failed_rows(spec: RunSpec, error: str) -> list[dict[str, Any]]:
    """Rows of a run that raised: coordinates and the error, nothing measured."""
    return [
        {c: None for c in COLUMNS} | coordinates(spec, mode) | {"error": error}
        for mode in spec.modes
    ]


def write_results(rows: Sequence[Mapping[str, Any]], out: Path) -> tuple[Path, Path]:
    """Write ``results.csv`` and ``results.json`` (rows in the given order)."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out / "results.csv", out / "results.json"
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k)) for k in COLUMNS})
    json_path.write_text(json.dumps(list(rows), indent=1, sort_keys=False) + "\n")
    return csv_path, json_path


def read_results(path: Path) -> list[dict[str, Any]]:
    """Rows of a ``results.json``."""
    rows = json.loads(path.read_text())
    if not isinstance(rows, list):
        raise ValueError(f"{path}: not a list of result rows")
    return rows


def _csv_value(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return value


def select(rows: Iterable[Mapping[str, Any]], **where: Any) -> list[Mapping[str, Any]]:
    """Rows whose columns equal every ``where`` value (failed rows left out)."""
    return [
        r for r in rows if r.get("error") is None and all(r.get(k) == v for k, v in where.items())
    ]
