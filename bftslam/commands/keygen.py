"""``bftslam keygen --robot ID --out FILE`` (or ``--simulator``): a fresh random Ed25519
identity."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from bftslam.errors import CliError
from node import crypto


def register(subparsers: Any) -> None:
    """Add the ``keygen`` subcommand."""
    p = subparsers.add_parser(
        "keygen",
        help="generate a robot's (or the simulator's) Ed25519 key file",
        description="Generate a fresh random Ed25519 identity for one robot (or the simulator) "
        "and write it as a key file; print its public key (what `bftslam genesis --keys` "
        "(--simulator-key) puts in the genesis).",
    )
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--robot", type=int, help="robot id (0..65535)")
    who.add_argument(
        "--simulator",
        action="store_true",
        help="the simulator's key: it seals the clock, sensors and control nodes act on",
    )
    p.add_argument("--out", required=True, help="key file to write (JSON, mode 0600)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write a random key file and print its public key."""
    if args.simulator:
        return _simulator(args)
    if not 0 <= args.robot <= 0xFFFF:
        raise CliError(f"--robot must be in 0..65535, got {args.robot}")
    out = Path(args.out)
    if out.exists() and not args.force:
        raise CliError(f"{out}: already exists (use --force to overwrite)")
    key = crypto.make_key_file(args.robot, crypto.random_seed())
    try:
        crypto.save_key_file(out, key)
    except OSError as exc:
        raise CliError(f"{out}: cannot write: {exc.strerror or exc}") from exc
    print(f"robot {key.robot}: public key {key.public_key.hex()} -> {out}")
    return 0


def _simulator(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not args.force:
        raise CliError(f"{out}: already exists (use --force to overwrite)")
    seed = crypto.random_seed()
    try:
        crypto.save_simulator_key_file(out, seed)
    except OSError as exc:
        raise CliError(f"{out}: cannot write: {exc.strerror or exc}") from exc
    print(f"simulator: public key {crypto.public_key(seed).hex()} -> {out}")
    return 0
