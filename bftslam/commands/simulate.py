"""``bftslam simulate``: the pymunk world over Zenoh, paced at ``--speed`` x real time.

As a long-running service (``docker compose``, several hosts) ``--forever`` keeps simulating
past the scenario's duration, ``--wait-for-nodes`` holds the first step until every robot's
node serves its queryables, and ``--run-info`` publishes the run metadata that ``bftslam
swarm`` publishes itself (the recorder, the dashboard and ``evaluate`` read it). ``--faults``
(default: the scenario's own ``[[fault]]`` array) partitions the proximity graph and drops links
from it (``simulator.faults``; kills and restarts are the launcher's).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from pathlib import Path
from typing import Any

from bftslam.commands.zenoh_flags import add_zenoh_flags, open_transport
from bftslam.errors import CliError, RunFailure
from bftslam.shutdown import stop_on_signals
from node.crypto import load_simulator_key_file, public_key
from node.documents import RunInfo
from node.errors import DecodeError, GenesisError, KeyFileError
from node.genesis import load_genesis
from node.keys import Keys
from node.sealed import Sealer
from node.transport.zenoh_adapter import ZenohTransport
from simulator.errors import ScenarioError
from simulator.faults import FaultSchedule, load_faults
from simulator.keyframe_log import serve_keyframe_log
from simulator.publishing import sealed
from simulator.scenario import Scenario, load_scenario
from simulator.simulation import Simulation
from simulator.tiling import LAYOUTS, laid_out


def register(subparsers: Any) -> None:
    """Add ``simulate``."""
    p = subparsers.add_parser(
        "simulate",
        help="run the simulator and publish over Zenoh",
        description="Run the simulated world (robots, odometry, scenes, proximity) and publish "
        "it over Zenoh, paced at --speed times real time. As a service: --forever, "
        "--wait-for-nodes and --run-info.",
    )
    p.add_argument("--swarm", required=True, help="swarm id (the genesis's)")
    p.add_argument(
        "--genesis",
        metavar="FILE",
        help="the swarm's genesis JSON (its hash is the chain id every message is sealed for)",
    )
    p.add_argument(
        "--key",
        metavar="FILE",
        help="the simulator's key file (its public key is the genesis's simulator_key); "
        "--genesis and --key are required: nodes act only on what this key seals",
    )
    p.add_argument(
        "--scenario",
        default="thesis",
        metavar="FILE|NAME",
        help="scenario TOML file or shipped name (default %(default)s)",
    )
    p.add_argument("--seed", type=int, default=None, help="seed (default: the scenario's)")
    p.add_argument(
        "--robots",
        type=int,
        default=None,
        help="robot count: the scenario's arena tiled to hold them (simulator/tiling.py)",
    )
    p.add_argument(
        "--layout",
        choices=LAYOUTS,
        default="tiled",
        help="with --robots: the scenario's starting poses tiled (default), or seeded random "
        "placement",
    )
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
    p.add_argument(
        "--forever",
        action="store_true",
        help="keep simulating past the duration until SIGINT/SIGTERM (services)",
    )
    p.add_argument(
        "--wait-for-nodes",
        type=float,
        default=None,
        metavar="S",
        help="before the first step, wait up to S wall seconds for every robot's node",
    )
    p.add_argument(
        "--run-info",
        metavar="FILE",
        help="JSON object (byzantine, attack, mode, ...) to publish as the run metadata",
    )
    p.add_argument(
        "--faults",
        metavar="FILE",
        help="[[fault]] TOML whose partitions and drops shape the proximity graph "
        "(default: the scenario's [[fault]] array)",
    )
    add_zenoh_flags(p)
    p.set_defaults(func=run)


def faults_from_args(args: argparse.Namespace, scenario: Scenario) -> FaultSchedule:
    """``--faults`` (else the scenario file's ``[[fault]]``), checked; one-line ``CliError``."""
    try:
        return load_faults(args.faults or args.scenario).check(scenario.n_robots)
    except ScenarioError as exc:
        raise CliError(str(exc)) from exc


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Load the scenario, lay it out for ``--robots`` (``simulator.tiling.laid_out``: printed on
    stderr) and apply ``--duration``; one-line ``CliError`` on a bad file."""
    try:
        scenario = load_scenario(args.scenario)
        if args.robots is not None:
            scenario, layout = laid_out(scenario, args.robots, args.layout)
            print(f"simulate: layout {layout}", file=sys.stderr, flush=True)
        if args.duration is not None:
            scenario = scenario.with_overrides(duration_s=args.duration)
        return scenario
    except ScenarioError as exc:
        raise CliError(str(exc)) from exc


def sealer_from_args(args: argparse.Namespace) -> Sealer:
    """The sealer of ``--key`` for ``--genesis``; one-line ``CliError`` when the files are bad,
    name another swarm, or the key is not the genesis's ``simulator_key``."""
    if args.genesis is None or args.key is None:
        raise CliError("simulate needs --genesis FILE and --key FILE (the simulator's key)")
    try:
        genesis = load_genesis(args.genesis)
        seed = load_simulator_key_file(args.key)
    except (GenesisError, KeyFileError) as exc:
        raise CliError(str(exc)) from exc
    if genesis.swarm != args.swarm:
        raise CliError(f"{args.genesis}: genesis of swarm {genesis.swarm!r}, not {args.swarm!r}")
    if genesis.simulator_key != public_key(seed):
        raise CliError(f"{args.key}: not the simulator_key of {args.genesis}")
    return Sealer(seed, genesis.genesis_hash)


def read_run_info(path: str) -> dict[str, Any]:
    """The JSON object of ``--run-info``; one-line ``CliError`` when it is not one."""
    try:
        info = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise CliError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CliError(f"{path}: not a JSON document: {exc}") from exc
    if not isinstance(info, dict):
        raise CliError(f"{path}: the run info must be a JSON object")
    try:
        RunInfo.from_json({"type": RunInfo.TYPE, "v": RunInfo.VERSION, **info})
    except DecodeError as exc:
        raise CliError(f"{path}: not a run info: {exc}") from exc
    return info


def wait_for_nodes(
    transport: ZenohTransport, keys: Keys, robots: int, timeout_s: float, stop: threading.Event
) -> None:
    """Block until every robot's ``state`` queryable is served (its node subscribed first)."""
    deadline = time.monotonic() + timeout_s
    for robot in range(robots):
        key = keys.robot(robot, "state")
        while not stop.is_set() and not transport.wait_for_queryables(key, 1.0):
            if time.monotonic() > deadline:
                raise RunFailure(f"robot {robot}'s node did not come up within {timeout_s:.0f} s")


def publish_run_info(
    transport: ZenohTransport,
    keys: Keys,
    info: dict[str, Any],
    scenario: Scenario,
    args: argparse.Namespace,
) -> None:
    """Publish the run metadata, completed from our own flags, once someone listens."""
    run = RunInfo.from_json(
        {
            "type": RunInfo.TYPE,
            "v": RunInfo.VERSION,
            "swarm": keys.swarm,
            "robots": scenario.n_robots,
            "duration_s": None if args.forever else scenario.duration_s,
            "seed": scenario.seed if args.seed is None else args.seed,
            "speed": args.speed,
            **info,
            "wall_start": time.time(),
        }
    )
    key = keys.swarm_topic("run")
    if not transport.wait_for_subscribers(key, 15.0):
        logging.getLogger("bftslam.simulator").warning("nobody records the run metadata")
    transport.publish(key, json.dumps(run.to_json()).encode())


def run(args: argparse.Namespace) -> int:
    """Handler of ``simulate``."""
    logging.basicConfig(level=logging.WARNING, format="simulator: %(message)s")
    if args.speed < 0:
        raise CliError("--speed must be >= 0")
    if args.seed is not None and args.seed < 0:
        raise CliError("--seed must be >= 0")
    if args.wait_for_nodes is not None and args.wait_for_nodes <= 0:
        raise CliError("--wait-for-nodes must be > 0")
    scenario = scenario_from_args(args)
    faults = faults_from_args(args, scenario)
    info = read_run_info(args.run_info) if args.run_info is not None else None
    sealer = sealer_from_args(args)
    keys = Keys(args.swarm)
    end = float("inf") if args.forever else scenario.duration_s
    with stop_on_signals() as stop, open_transport(args) as transport:
        if args.wait_for_nodes is not None:
            wait_for_nodes(transport, keys, scenario.n_robots, args.wait_for_nodes, stop)
        if info is not None:
            publish_run_info(transport, keys, info, scenario, args)
        sim = Simulation(scenario, seed=args.seed, faults=faults, link_faults=True)
        serve_keyframe_log(transport, keys, sim, lambda: sim.t, sealer)
        start = time.monotonic()
        while sim.t < end and not stop.is_set():
            if args.speed > 0:
                lag = start + sim.t / args.speed - time.monotonic()
                if lag > 0 and stop.wait(lag):
                    break
            for msg in sim.step():
                transport.publish(*sealed(keys, sealer, msg))
    return 0
