"""``bftslam node``: one robot's node service over Zenoh."""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path
from typing import Any

from bftslam.commands.zenoh_flags import add_zenoh_flags, open_transport
from bftslam.errors import CliError
from bftslam.run_config import NodeArgs
from bftslam.shutdown import stop_on_signals
from node.attacks import AttackError, Collude
from node.crypto import load_key_file
from node.errors import GenesisError, KeyFileError, NodeError, StoreError
from node.genesis import load_genesis
from node.mapping.lazy import optimise
from node.runtime import NodeRuntime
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
    NodeArgs.add_arguments(p)
    add_zenoh_flags(p)
    p.set_defaults(func=run)


def build_runtime(args: argparse.Namespace) -> tuple[NodeRuntime, BlockStore]:
    """Load genesis, key and store; one-line ``CliError`` naming the file on any problem."""
    flags = NodeArgs.from_args(args)
    if flags.seed < 0:
        raise CliError("--seed must be >= 0")
    try:
        genesis = load_genesis(flags.genesis)
    except GenesisError as exc:
        raise CliError(str(exc)) from exc
    try:
        key = load_key_file(flags.key)
    except KeyFileError as exc:
        raise CliError(str(exc)) from exc
    if key.robot != flags.robot:
        raise CliError(f"{flags.key}: key of robot {key.robot}, not of robot {flags.robot}")
    try:
        config = flags.config()
    except (AttackError, NodeError) as exc:
        raise CliError(str(exc)) from exc
    if isinstance(config.attack, Collude) and flags.robot not in config.attack.group:
        raise CliError(
            f"--attack {flags.attack}: robot {flags.robot} is not in its colluding group"
        )
    data = flags.data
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
    try:
        runtime = NodeRuntime(config, genesis, key.private_key, store, optimiser=optimise)
    except NodeError as exc:
        store.close()
        raise CliError(str(exc)) from exc
    return runtime, store


def run(args: argparse.Namespace) -> int:
    """Handler of ``node``."""
    logging.basicConfig(level=logging.WARNING, format=f"node {args.robot}: %(message)s")
    runtime, store = build_runtime(args)
    head = runtime.ledger.head
    # One line for the operator: a restarted node resumes from the chain in its data directory.
    print(
        f"node {args.robot}: ledger {Path(args.data) / 'ledger.sqlite'} at height {head.height} "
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
