"""``bftslam node``: one robot's node service over Zenoh."""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path
from typing import Any

from bftslam.commands.zenoh_flags import add_zenoh_flags, open_transport
from bftslam.errors import CliError
from bftslam.shutdown import stop_on_signals
from node.attacks import ATTACK_KINDS, AttackError, Collude, parse_attack
from node.crypto import load_key_file
from node.errors import GenesisError, KeyFileError, NodeError, StoreError
from node.genesis import load_genesis
from node.mapping.pgo import optimise
from node.runtime import MODES, NodeConfig, NodeRuntime
from node.service import NodeService
from node.store import BlockStore


def register(subparsers: Any) -> None:
    """Add ``node``."""
    p = subparsers.add_parser(
        "node",
        help="run one robot's node service over Zenoh",
        description="Run one robot's node service over Zenoh until SIGINT or SIGTERM: its "
        "ledger (SQLite in --data), the loop-closure contract, block production and its map. A "
        "restarted node resumes from its data directory.",
    )
    p.add_argument("--id", type=int, required=True, help="robot id (an authority of the genesis)")
    p.add_argument("--genesis", required=True, metavar="FILE", help="genesis JSON")
    p.add_argument("--key", required=True, metavar="FILE", help="this robot's key file")
    p.add_argument("--data", required=True, metavar="DIR", help="data directory (SQLite ledger)")
    p.add_argument(
        "--mode",
        choices=MODES,
        default="secured",
        help="which loop closures enter the map (default %(default)s)",
    )
    p.add_argument(
        "--attack",
        default=None,
        metavar="KIND[:PARAM][@GROUP]",
        help=f"Byzantine behaviour, one of {', '.join(ATTACK_KINDS)} (see node.attacks; "
        "default honest)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the node's own randomness")
    p.add_argument(
        "--no-proximity-filter",
        action="store_true",
        help="process peers' messages regardless of the proximity graph",
    )
    p.add_argument(
        "--pgo-interval",
        type=float,
        default=60.0,
        metavar="S",
        help="simulated seconds between map optimisations (default %(default)s)",
    )
    add_zenoh_flags(p)
    p.set_defaults(func=run)


def build_runtime(args: argparse.Namespace) -> tuple[NodeRuntime, BlockStore]:
    """Load genesis, key and store; one-line ``CliError`` naming the file on any problem."""
    if args.seed < 0:
        raise CliError("--seed must be >= 0")
    try:
        genesis = load_genesis(args.genesis)
    except GenesisError as exc:
        raise CliError(str(exc)) from exc
    try:
        key = load_key_file(args.key)
    except KeyFileError as exc:
        raise CliError(str(exc)) from exc
    if key.robot != args.id:
        raise CliError(f"{args.key}: key of robot {key.robot}, not of robot {args.id}")
    try:
        attack = parse_attack(args.attack)
    except AttackError as exc:
        raise CliError(str(exc)) from exc
    if isinstance(attack, Collude) and args.id not in attack.group:
        raise CliError(f"--attack {args.attack}: robot {args.id} is not in its colluding group")
    data = Path(args.data)
    try:
        data.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"{data}: cannot create data directory: {exc.strerror}") from exc
    if not os.access(data, os.W_OK):
        raise CliError(f"{data}: data directory is not writable")
    try:
        store = BlockStore(data / "ledger.sqlite", genesis)
    except StoreError as exc:
        raise CliError(str(exc)) from exc
    config = NodeConfig(
        robot=args.id,
        mode=args.mode,
        attack=attack,
        seed=args.seed,
        proximity_filter=not args.no_proximity_filter,
        pgo_interval_s=args.pgo_interval,
    )
    try:
        runtime = NodeRuntime(config, genesis, key.private_key, store, optimiser=optimise)
    except NodeError as exc:
        store.close()
        raise CliError(str(exc)) from exc
    return runtime, store


def run(args: argparse.Namespace) -> int:
    """Handler of ``node``."""
    logging.basicConfig(level=logging.WARNING, format=f"node {args.id}: %(message)s")
    runtime, store = build_runtime(args)
    head = runtime.ledger.head
    # One line for the operator: a restarted node resumes from the chain in its data directory.
    print(
        f"node {args.id}: ledger {Path(args.data) / 'ledger.sqlite'} at height {head.height} "
        f"({head.hash.hex()[:8]}), mode {args.mode}, attack {args.attack or 'none'}",
        flush=True,
    )
    try:
        with stop_on_signals() as stop, open_transport(args) as transport:
            service = NodeService(runtime, transport)
            service.start()
            service.run(stop)
    finally:
        store.close()
    return 0
