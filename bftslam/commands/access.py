"""``bftslam access``: write a swarm's Zenoh credentials and the router's access control."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from bftslam.errors import CliError
from bftslam.zenoh_access import identities, write_access
from node.keys import SWARM_PATTERN


def register(subparsers: Any) -> None:
    """Add ``access``."""
    p = subparsers.add_parser(
        "access",
        help="write a swarm's Zenoh credentials and access control",
        description="Write fresh Zenoh credentials for every identity of a swarm (robot<i>, "
        "simulator, recorder, dashboard) and the router's configuration: user-password "
        "authentication and access control that lets robot i publish only under robot/i, "
        "only the simulator publish the clock, proximity, control, sensors and ground truth, "
        "and the recorder and dashboard only subscribe and query (docs/security.md). Files "
        "are mode 0600 in a 0700 directory.",
    )
    p.add_argument("--swarm", required=True, help="swarm id (the genesis's)")
    p.add_argument("--robots", type=int, required=True, metavar="N", help="robots 0..N-1")
    p.add_argument("--out", required=True, metavar="DIR", help="directory to write")
    p.add_argument(
        "--listen", action="append", required=True, metavar="ENDPOINT", help="router endpoint"
    )
    p.add_argument(
        "--connect",
        action="append",
        required=True,
        metavar="ENDPOINT",
        help="the endpoint clients dial (their --connect flag replaces it)",
    )
    p.add_argument(
        "--keep",
        action="store_true",
        help="keep the files of an earlier run when they are there (services that restart)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the files; print where."""
    if not SWARM_PATTERN.match(args.swarm):
        raise CliError("--swarm must be 1..64 of [A-Za-z0-9_-]")
    if not 1 <= args.robots <= 1024:
        raise CliError(f"--robots must be in 1..1024, got {args.robots}")
    out = Path(args.out)
    if args.keep and (out / "router.json5").is_file():
        print(f"access: keeping the credentials in {out}")
        return 0
    try:
        write_access(out, args.swarm, args.robots, list(args.listen), list(args.connect))
    except OSError as exc:
        raise CliError(f"{out}: cannot write: {exc.strerror or exc}") from exc
    print(f"access: {len(identities(args.robots))} identities and router.json5 -> {out}")
    return 0
