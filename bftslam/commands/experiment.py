"""``bftslam experiment SUITE [--seeds N] [--jobs J | --cluster ADDRESS] [--out DIR]``:
in-process experiment suites (``bftslam.experiment``) on local workers or a Dask cluster:
results.csv/json, figures and report.md."""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

from bftslam.errors import CliError
from bftslam.experiment.figures import write_figures
from bftslam.experiment.report import publish, write_report
from bftslam.experiment.runner import ClusterError, run_suite
from bftslam.experiment.suite import SuiteError, load_suite, suite_names


def register(subparsers: Any) -> None:
    """Add ``experiment``."""
    p = subparsers.add_parser(
        "experiment",
        help="run an experiment suite in process (thesis, collusion, scale or a TOML file)",
        description="Run an experiment suite in process: the same simulator, node, ledger, "
        "contract and PGO code on an in-memory bus, one worker process per job, bit-reproducible "
        "per seed. Writes results.csv, results.json, figures/ and report.md into --out.",
    )
    p.add_argument(
        "suite", metavar="SUITE", help=f"shipped suite ({', '.join(suite_names())}) or TOML file"
    )
    p.add_argument("--seeds", type=_positive, default=None, help="seeds 1..N (default: suite's)")
    p.add_argument(
        "--jobs", type=_positive, default=None, help="worker processes (default: CPU count)"
    )
    p.add_argument(
        "--cluster",
        metavar="ADDRESS",
        default=None,
        help="run on the Dask distributed cluster whose scheduler listens at ADDRESS "
        "(e.g. tcp://10.0.0.1:8786; pip install 'bftslam[cluster]') instead of local workers",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default experiments/<suite>-<date-time>)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="simulated seconds of every run (default: the suite's; for quick looks)",
    )
    p.add_argument(
        "--initial-loop-closures",
        action="store_true",
        default=None,
        help="the thesis's artificial loop closure between each honest robot and robot 0",
    )
    p.add_argument(
        "--publish",
        type=Path,
        default=None,
        metavar="DOC.md",
        help="also put the report and figures into this document (e.g. docs/results.md)",
    )
    p.set_defaults(func=run)


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError("must be >= 1")
    return value


def run(args: argparse.Namespace) -> int:
    """Run the suite, write results, figures and the report; print where they are."""
    try:
        suite = load_suite(args.suite)
    except SuiteError as exc:
        raise CliError(str(exc)) from exc
    if args.duration is not None:
        if not args.duration > 0:
            raise CliError(f"--duration must be > 0, got {args.duration}")
        studies = tuple(dataclasses.replace(s, duration_s=args.duration) for s in suite.studies)
        suite = dataclasses.replace(suite, studies=studies)
    if args.cluster is not None and args.jobs is not None:
        raise CliError("--jobs sizes the local pool; with --cluster the cluster's workers run")
    out = args.out or Path("experiments") / f"{suite.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"{out}: cannot create the output folder: {exc.strerror or exc}") from exc
    try:
        result = run_suite(
            suite, out, args.seeds, args.jobs, args.initial_loop_closures, cluster=args.cluster
        )
    except ClusterError as exc:
        raise CliError(str(exc)) from exc
    figures = write_figures(result.rows, out)
    report = write_report(suite, result, figures, out)
    if args.publish is not None:
        try:
            publish(report, figures, args.publish, suite.name)
        except OSError as exc:
            raise CliError(f"{args.publish}: cannot write: {exc.strerror or exc}") from exc
        print(f"published the report into {args.publish}")
    ok = len(
        {
            (r["study"], r["robots"], r["byzantine"], r["attack"], r["threshold"], r["seed"])
            for r in result.rows
        }
    ) - len(result.failures)
    print(f"{suite.name}: {ok} runs in {result.wall_s:.0f} s, {len(result.failures)} failed")
    for run_id, seed, error in result.failures:
        print(f"  failed: {run_id} (seed {seed}): {error}")
    print(f"wrote {out / 'results.csv'}, {out / 'results.json'}, {report}, {len(figures)} figures")
    return 1 if result.failures else 0
