"""``bftslam simulate``: the pymunk world over Zenoh, paced at ``--speed`` x real time."""

from __future__ import annotations

import argparse
import logging
import time
from typing import Any

from bftslam.commands.zenoh_flags import add_zenoh_flags, open_transport
from bftslam.errors import CliError
from bftslam.shutdown import stop_on_signals
from node.keys import Keys
from node.messages import encode_message
from simulator.errors import ScenarioError
from simulator.publishing import key_for
from simulator.scenario import Scenario, load_scenario
from simulator.simulation import Simulation


def register(subparsers: Any) -> None:
    """Add ``simulate``."""
    p = subparsers.add_parser("simulate", help="run the simulator and publish over Zenoh")
    p.add_argument("--swarm", required=True, help="swarm id (the genesis's)")
    p.add_argument(
        "--scenario",
        default="thesis",
        metavar="FILE|NAME",
        help="scenario TOML file or shipped name (default %(default)s)",
    )
    p.add_argument("--seed", type=int, default=None, help="seed (default: the scenario's)")
    p.add_argument("--robots", type=int, default=None, help="override the robot count")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="simulated seconds (default: the scenario's)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=20.0,
        help="simulated seconds per wall second; 0 = as fast as possible",
    )
    add_zenoh_flags(p)
    p.set_defaults(func=run)


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Load the scenario and apply the overrides; one-line ``CliError`` on a bad file."""
    try:
        scenario = load_scenario(args.scenario)
        overrides: dict[str, Any] = {}
        if args.robots is not None:
            overrides["n_robots"] = args.robots
        if args.duration is not None:
            overrides["duration_s"] = args.duration
        return scenario.with_overrides(**overrides) if overrides else scenario
    except ScenarioError as exc:
        raise CliError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    """Handler of ``simulate``."""
    logging.basicConfig(level=logging.WARNING, format="simulator: %(message)s")
    if args.speed < 0:
        raise CliError("--speed must be >= 0")
    scenario = scenario_from_args(args)
    keys = Keys(args.swarm)
    with stop_on_signals() as stop, open_transport(args) as transport:
        sim = Simulation(scenario, seed=args.seed)
        start = time.monotonic()
        while sim.t < scenario.duration_s and not stop.is_set():
            if args.speed > 0:
                lag = start + sim.t / args.speed - time.monotonic()
                if lag > 0 and stop.wait(lag):
                    break
            for msg in sim.step():
                transport.publish(key_for(keys, msg), encode_message(msg))
    return 0
