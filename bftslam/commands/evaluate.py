"""``bftslam evaluate run.mcap --out DIR [--node ID]``: APE, coverage and contract metrics."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from bftslam.errors import CliError
from bftslam.evaluation.run import RunDataError, evaluate, headline, load_run, write_outputs


def register(subparsers: Any) -> None:
    """Add the ``evaluate`` subcommand."""
    p = subparsers.add_parser(
        "evaluate",
        help="evaluate a recorded run (MCAP)",
        description="Evaluate a recorded run: APE of a node's map against ground truth, map "
        "coverage and contract metrics. Writes summary.json, TUM trajectories (tum/), graph.g2o, "
        "trajectories.png and ape_box.png into --out and prints the headline.",
    )
    p.add_argument("recording", metavar="RUN.mcap", help="recording of `bftslam record`")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--node",
        type=int,
        metavar="ID",
        help="node whose map is evaluated (default: lowest honest)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write summary.json, TUM files, graph.g2o and plots; print the headline."""
    try:
        data = load_run(args.recording)
        evaluation = evaluate(data, args.node)
    except RunDataError as exc:
        raise CliError(str(exc)) from exc
    out = Path(args.out)
    try:
        write_outputs(data, evaluation, out)
    except OSError as exc:
        raise CliError(f"{out}: cannot write: {exc.strerror or exc}") from exc
    print(headline(evaluation.summary))
    print(f"wrote {out / 'summary.json'}, {out / 'tum'}/, graph.g2o, trajectories.png, ape_box.png")
    return 0
