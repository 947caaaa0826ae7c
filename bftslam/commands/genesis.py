"""``bftslam genesis``: write a swarm's genesis file from key files or dev keys."""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

from bftslam.commands.contract import (
    CONTRACT_PARAM_HELP,
    contract_param_type,
    contract_params_from_values,
)
from bftslam.errors import CliError
from contracts import ContractParams
from node import crypto
from node.errors import GenesisError, KeyFileError
from node.genesis import Genesis, save_genesis


def register(subparsers: Any) -> None:
    """Add the ``genesis`` subcommand."""
    p = subparsers.add_parser(
        "genesis",
        help="write a genesis file",
        description="Write a swarm's genesis file: its authorities (from key files, or N "
        "robots with INSECURE development keys), consensus timing and contract parameters. "
        "Every node of the swarm starts from the same file.",
    )
    p.add_argument("--out", required=True, help="genesis JSON file to write")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--keys", nargs="+", metavar="KEY.json", help="authority key files")
    src.add_argument("--robots", type=int, metavar="N", help="N robots with INSECURE dev keys")
    p.add_argument(
        "--keys-dir",
        help="with --robots: where to write the dev key files (robot-N.json, simulator.json)",
    )
    p.add_argument(
        "--simulator-key",
        metavar="FILE",
        help="the simulator's key file (role simulator): its public key seals the clock, "
        "sensors and control nodes act on (required with --keys; --robots: the dev key)",
    )
    p.add_argument("--swarm", default="dev", help="swarm id (default: dev)")
    p.add_argument(
        "--block-period",
        type=float,
        default=5.0,
        metavar="S",
        help="simulated seconds between blocks (default %(default)s)",
    )
    p.add_argument(
        "--signer-limit",
        type=int,
        default=0,
        metavar="L",
        help="sign at most one of L consecutive blocks (default floor(N/2)+1)",
    )
    p.add_argument(
        "--out-of-turn-delay",
        type=float,
        default=1.0,
        metavar="S",
        help="extra seconds an out-of-turn signer waits per rank behind the in-turn one "
        "(default %(default)s)",
    )
    p.add_argument(
        "--genesis-time",
        type=float,
        default=0.0,
        metavar="S",
        help="timestamp of the genesis block, simulated seconds (default %(default)s)",
    )
    group = p.add_argument_group("contract parameters")
    defaults = ContractParams()
    for f in fields(ContractParams):
        kind = contract_param_type(f.name)
        group.add_argument(
            "--" + f.name.replace("_", "-"),
            type=kind,
            default=None,
            dest="cp_" + f.name,
            metavar=kind.__name__.upper(),
            help=f"{CONTRACT_PARAM_HELP[f.name]} (default {getattr(defaults, f.name):g})",
        )
    p.set_defaults(func=run)


def _contract_params(args: argparse.Namespace) -> ContractParams:
    values = {
        f.name: getattr(args, "cp_" + f.name)
        for f in fields(ContractParams)
        if getattr(args, "cp_" + f.name) is not None
    }
    return contract_params_from_values(values)


def run(args: argparse.Namespace) -> int:
    """Build, validate and write the genesis; print its hash."""
    params = _contract_params(args)
    authorities: list[tuple[int, bytes]] = []
    simulator_key: bytes | None = None
    if args.simulator_key is not None:
        try:
            simulator_key = crypto.public_key(crypto.load_simulator_key_file(args.simulator_key))
        except KeyFileError as exc:
            raise CliError(str(exc)) from exc
    if args.robots is not None:
        if not 1 <= args.robots <= 1024:
            raise CliError(f"--robots must be in 1..1024, got {args.robots}")
        keys_dir = Path(args.keys_dir) if args.keys_dir else None
        if keys_dir is not None:
            try:
                keys_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise CliError(f"{keys_dir}: cannot create: {exc.strerror or exc}") from exc
        for robot in range(args.robots):
            seed = crypto.dev_key(robot)
            key = crypto.make_key_file(robot, seed, insecure_dev_key=True)
            authorities.append((robot, key.public_key))
            if keys_dir is not None:
                path = keys_dir / f"robot-{robot}.json"
                try:
                    crypto.save_key_file(path, key)
                except OSError as exc:
                    raise CliError(f"{path}: cannot write: {exc.strerror or exc}") from exc
        if simulator_key is None:
            seed = crypto.dev_simulator_key()
            simulator_key = crypto.public_key(seed)
            if keys_dir is not None:
                path = keys_dir / "simulator.json"
                try:
                    crypto.save_simulator_key_file(path, seed, insecure_dev_key=True)
                except OSError as exc:
                    raise CliError(f"{path}: cannot write: {exc.strerror or exc}") from exc
        print(
            "warning: INSECURE dev keys (derivable by anyone); for tests and simulations only",
            file=sys.stderr,
        )
    else:
        if args.keys_dir:
            raise CliError("--keys-dir is only used with --robots")
        for path in args.keys:
            try:
                key = crypto.load_key_file(path)
            except KeyFileError as exc:
                raise CliError(str(exc)) from exc
            authorities.append((key.robot, key.public_key))
        if simulator_key is None:
            raise CliError("--keys needs --simulator-key FILE (the simulator's key file)")
    try:
        genesis = Genesis(
            swarm=args.swarm,
            authorities=tuple(authorities),
            contract_params=params,
            block_period_s=args.block_period,
            signer_limit=args.signer_limit,
            out_of_turn_delay_s=args.out_of_turn_delay,
            genesis_time=args.genesis_time,
            simulator_key=simulator_key,
        )
    except GenesisError as exc:
        raise CliError(f"genesis: {exc}") from exc
    try:
        save_genesis(args.out, genesis)
    except OSError as exc:
        raise CliError(f"{args.out}: cannot write: {exc.strerror or exc}") from exc
    print(
        f"genesis {genesis.genesis_hash.hex()[:16]}: swarm {genesis.swarm!r}, "
        f"{genesis.n} authorities, signer limit {genesis.signer_limit} -> {args.out}"
    )
    return 0
