"""``bftslam swarm``: the main job, an N-robot swarm on this machine (see ``bftslam.swarm``)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from bftslam.errors import CliError, RunFailure, SwarmError, SwarmOptionsError
from bftslam.swarm import SwarmOptions, run_swarm
from node.attacks import ATTACK_KINDS
from node.runtime import MODES
from simulator.tiling import LAYOUTS


def register(subparsers: Any) -> None:
    """Add ``swarm``."""
    d = SwarmOptions()
    p = subparsers.add_parser(
        "swarm",
        help="run a whole swarm on this machine (router, recorder, nodes, simulator), "
        "then evaluate it",
        description="Run a whole swarm on this machine, one process per service over Zenoh: a "
        "router, the recorder, the dashboard, one node per robot and the simulator; then "
        "evaluate the recording. Everything lands in --out: run.mcap, genesis.json, keys/, "
        "node<i>/, logs/ and evaluation/.",
    )
    p.add_argument(
        "--robots",
        type=int,
        default=d.robots,
        help="3..64; the scenario's arena is tiled to hold them (default %(default)s)",
    )
    p.add_argument(
        "--layout",
        choices=LAYOUTS,
        default=d.layout,
        help="tiled: the scenario's starting poses, tiled as the scale suite does (the first "
        "N of the smallest tiling that holds N); random: seeded random placement in that "
        "arena (default %(default)s)",
    )
    p.add_argument(
        "--byzantine",
        type=int,
        default=d.byzantine,
        help="how many robots are Byzantine: the last ids (default %(default)s)",
    )
    p.add_argument(
        "--attack",
        default=d.attack,
        help=f"attack of the Byzantine robots: {', '.join(ATTACK_KINDS)} (default %(default)s)",
    )
    p.add_argument(
        "--mode",
        choices=MODES,
        default=d.mode,
        help="how the maps are made: secured = the contract's validated loop closures as known "
        "inliers of GTSAM's GNC, pending ones weighed by it, refused ones left out; "
        "contract-only = validated ones only, least squares (the thesis); gnc = every proposal "
        "through GNC; unsecured = every proposal, least squares (default %(default)s)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=d.duration,
        metavar="S",
        help="simulated seconds (default %(default)s)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=d.speed,
        help="simulated seconds per wall second (default %(default)s)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=d.seed,
        help="seed of the simulator and of the nodes (default %(default)s)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default runs/<date-time>)"
    )
    p.add_argument(
        "--scenario",
        default=d.scenario,
        help="scenario file or shipped name: demo (default: the thesis scenario with every "
        "robot starting in a row at one scene, validated loop closures within a simulated "
        "minute), thesis (the thesis's starting poses), ...",
    )
    p.add_argument(
        "--faults",
        default=None,
        metavar="FILE",
        help="[[fault]] TOML: kill, restart, partition, heal, drop (simulator.faults; "
        "default: the scenario's own [[fault]] array)",
    )
    p.add_argument(
        "--signer-limit",
        type=int,
        default=None,
        help="PoA signer limit (default floor(N/2)+1; 1 disables it)",
    )
    p.add_argument(
        "--pgo-interval",
        type=float,
        default=None,
        metavar="S",
        help="simulated seconds between map optimisations (default 60, gnc 600)",
    )
    p.add_argument(
        "--no-proximity-filter",
        action="store_true",
        help="every node hears every other (radio range ignored)",
    )
    p.add_argument("--port", type=int, default=8000, help="dashboard port (default %(default)s)")
    p.add_argument("--no-dashboard", action="store_true", help="do not start the dashboard")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``swarm``."""
    out = args.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    opts = SwarmOptions(
        robots=args.robots,
        byzantine=args.byzantine,
        attack=args.attack,
        mode=args.mode,
        duration=args.duration,
        speed=args.speed,
        seed=args.seed,
        out=out,
        scenario=args.scenario,
        layout=args.layout,
        signer_limit=args.signer_limit,
        pgo_interval=args.pgo_interval,
        no_proximity_filter=args.no_proximity_filter,
        faults=args.faults,
        dashboard_port=None if args.no_dashboard else args.port,
    )
    try:
        summary = run_swarm(opts)
    except SwarmOptionsError as exc:
        raise CliError(str(exc)) from exc
    except SwarmError as exc:
        raise RunFailure(str(exc)) from exc
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0
