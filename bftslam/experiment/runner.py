"""Run a suite: every ``RunSpec`` in its own worker process, results and figures in one folder.

``run_suite(suite, out, seeds=None, jobs=None)`` writes:

- ``out/runs/<run id>/summary.json``: the spec and one evaluation summary per mode (no wall
  times: bit-identical for a seed), ``maps.json`` for seed 1 (the observer's map per mode and
  the ground truth, for trajectory figures);
- ``out/results.csv`` and ``out/results.json`` (``bftslam.experiment.results``);
- ``out/figures/*.png`` and ``out/report.md`` (``figures``, ``report``).

A run that raises is reported with its seed and becomes rows with ``error`` set; the suite goes
on. Workers are spawned (not forked) so no state leaks between runs.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from bftslam.experiment.results import failed_rows, row_of, write_results
from bftslam.experiment.single import RunOutcome, run_one
from bftslam.experiment.suite import RunSpec, Suite


@dataclass(frozen=True)
class SuiteResult:
    """Rows in spec order, the failures ``(run id, seed, error)``, wall time, output folder."""

    rows: list[dict[str, Any]]
    failures: list[tuple[str, int, str]]
    wall_s: float
    out: Path


def _work(spec: RunSpec) -> RunOutcome | str:
    """Worker entry: the outcome, or the error as one line (never raises).

    Node warnings (first drop of each reason) are silenced: the summaries count every drop.
    """
    logging.getLogger("bftslam.node").setLevel(logging.ERROR)
    try:
        return run_one(spec)
    except Exception as exc:
        tail = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{Path(tail.filename).name}:{tail.lineno}"
        return f"{type(exc).__name__}: {exc} (at {where})".replace("\n", " ")


def write_run(outcome: RunOutcome, out: Path) -> Path:
    """Write one run's ``summary.json`` (and ``maps.json`` for seed 1) under ``out/runs``."""
    folder = out / "runs" / outcome.spec.run_id
    folder.mkdir(parents=True, exist_ok=True)
    document = {"spec": outcome.spec.describe(), "modes": outcome.summaries}
    (folder / "summary.json").write_text(json.dumps(document, indent=1, sort_keys=True) + "\n")
    if outcome.spec.seed == 1:
        maps = {"ground_truth": outcome.ground_truth, "modes": outcome.maps}
        (folder / "maps.json").write_text(json.dumps(maps, separators=(",", ":")))
    return folder


def run_suite(
    suite: Suite,
    out: Path,
    seeds: int | None = None,
    jobs: int | None = None,
    initial_loop_closures: bool | None = None,
    console: Console | None = None,
    after_run: Callable[[RunSpec, RunOutcome | str], None] | None = None,
) -> SuiteResult:
    """Run every spec of ``suite`` on ``jobs`` worker processes (default: CPU count)."""
    start = time.perf_counter()
    specs = suite.runs(seeds, initial_loop_closures)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(specs) or 1))
    console = console or Console(stderr=True)
    out.mkdir(parents=True, exist_ok=True)
    rows_by_spec: dict[int, list[dict[str, Any]]] = {}
    failures: list[tuple[str, int, str]] = []

    def record(index: int, spec: RunSpec, outcome: RunOutcome | str) -> None:
        if isinstance(outcome, str):
            failures.append((spec.run_id, spec.seed, outcome))
            console.print(f"[red]run {spec.run_id} (seed {spec.seed}) failed:[/red] {outcome}")
            rows_by_spec[index] = failed_rows(spec, outcome)
        else:
            write_run(outcome, out)
            rows_by_spec[index] = [
                row_of(spec, mode, summary, outcome.sim_wall_s, outcome.wall_s, outcome.cpu_s)
                for mode, summary in outcome.summaries.items()
            ]
        if after_run is not None:
            after_run(spec, outcome)

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[last]}"),
    )
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task(f"{suite.name} ({jobs} jobs)", total=len(specs), last="")
        if jobs == 1:
            for index, spec in enumerate(specs):
                record(index, spec, _work(spec))
                progress.update(task, advance=1, last=spec.run_id)
        else:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
                # Runs of one seed share a simulated world (``SwarmSpec.reuse_simulation``, a
                # small per-worker cache): hand them out together.
                order = sorted(range(len(specs)), key=lambda i: (specs[i].seed, i))
                futures: dict[Future[RunOutcome | str], int] = {
                    pool.submit(_work, specs[i]): i for i in order
                }
                for future in as_completed(futures):
                    index = futures[future]
                    spec = specs[index]
                    try:
                        outcome = future.result()
                    except Exception as exc:
                        outcome = f"worker failed: {type(exc).__name__}: {exc}"
                    record(index, spec, outcome)
                    progress.update(task, advance=1, last=spec.run_id)
    rows = [row for i in sorted(rows_by_spec) for row in rows_by_spec[i]]
    write_results(rows, out)
    return SuiteResult(rows, failures, time.perf_counter() - start, out)
