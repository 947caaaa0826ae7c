"""Run a suite: every ``RunSpec`` in its own worker process, results and figures in one folder.

``run_suite(suite, out, seeds=None, jobs=None)`` writes:

- ``out/runs/<run id>/summary.json``: the spec and one evaluation summary per mode (no wall
  times: bit-identical for a seed), ``maps.json`` for seed 1 (the observer's map per mode and
  the ground truth, for trajectory figures);
- ``out/results.csv`` and ``out/results.json`` (``bftslam.experiment.results``);
- ``out/figures/*.png`` and ``out/report.md`` (``figures``, ``report``).

A run that raises is reported with its seed and becomes rows with ``error`` set; the suite goes
on. Workers are spawned (not forked) so no state leaks between runs.

``cluster=ADDRESS`` runs the same ``_work`` calls on an existing Dask distributed cluster
(``tcp://host:8786``; ``bftslam[cluster]``) instead of the local pool: every run is a seeded,
self-contained in-process swarm, so its outcome does not depend on where it ran, and the rows
are the local pool's but for the three timing columns. Workers should run one thread each
(``dask worker --nthreads 1``): a run is pure Python and holds the GIL.
"""

from __future__ import annotations

import functools
import json
import logging
import multiprocessing
import os
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from bftslam.experiment.results import failed_rows, row_of, write_results
from bftslam.experiment.single import RunOutcome, run_one
from bftslam.experiment.suite import RunSpec, Suite


class ClusterError(Exception):
    """The Dask cluster cannot be used (not installed, no scheduler at the address)."""


CONNECT_TIMEOUT_S = 20.0
"""Wall seconds to wait for the Dask scheduler to answer."""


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
    modes = {mode: summary.deterministic_json() for mode, summary in outcome.summaries.items()}
    document = {"spec": outcome.spec.describe(), "modes": modes}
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
    cluster: str | None = None,
) -> SuiteResult:
    """Run every spec of ``suite`` on ``jobs`` worker processes (default: CPU count), or on the
    Dask cluster whose scheduler listens at ``cluster`` (raises ``ClusterError``)."""
    start = time.perf_counter()
    specs = suite.runs(seeds, initial_loop_closures)
    client = _connect(cluster) if cluster is not None else None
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
    # Runs of one seed share a simulated world (``run_in_process(reuse_simulation=True)``, a small
    # per-worker cache): hand them out together.
    order = sorted(range(len(specs)), key=lambda i: (specs[i].seed, i))
    where = f"{jobs} jobs" if client is None else f"cluster {cluster}, {_describe(client)}"
    with ExitStack() as stack, Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task(f"{suite.name} ({where})", total=len(specs), last="")

        def done(index: int, outcome: RunOutcome | str) -> None:
            record(index, specs[index], outcome)
            progress.update(task, advance=1, last=specs[index].run_id)

        if client is None and jobs == 1:
            for index in range(len(specs)):
                done(index, _work(specs[index]))
        else:
            futures: dict[Any, int]
            completed: Callable[[Any], Iterable[Any]] = as_completed
            if client is not None:
                from distributed import as_completed as cluster_completed

                stack.callback(client.close)
                completed = functools.partial(cluster_completed, loop=client.loop)
                futures = {
                    client.submit(_work, specs[i], pure=False, key=f"{specs[i].run_id}-{i}"): i
                    for i in order
                }
            else:
                context = multiprocessing.get_context("spawn")
                pool = stack.enter_context(
                    ProcessPoolExecutor(max_workers=jobs, mp_context=context)
                )
                futures = {pool.submit(_work, specs[i]): i for i in order}
            for future in completed(futures):
                index = futures[future]
                try:
                    outcome = future.result()
                except Exception as exc:
                    outcome = f"worker failed: {type(exc).__name__}: {exc}"
                done(index, outcome)
    rows = [row for i in sorted(rows_by_spec) for row in rows_by_spec[i]]
    write_results(rows, out)
    return SuiteResult(rows, failures, time.perf_counter() - start, out)


def _connect(address: str) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address``; ``ClusterError``."""
    try:
        from distributed import Client
    except ImportError:
        raise ClusterError(
            "--cluster needs Dask distributed: pip install 'bftslam[cluster]' "
            "(on this machine and every worker's)"
        ) from None
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterError(f"no Dask scheduler answered at {address}: {exc}") from None


def _describe(client: Any) -> str:
    """``N workers, T threads`` of the cluster now."""
    workers = client.scheduler_info().get("workers", {})
    threads = sum(int(w.get("nthreads", 1)) for w in workers.values())
    return f"{len(workers)} workers, {threads} threads"
