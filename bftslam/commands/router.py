"""``bftslam router --listen tcp/127.0.0.1:7447 [--config F]``: a Zenoh router until a signal."""

from __future__ import annotations

import argparse
from typing import Any

from bftslam.commands.zenoh_flags import transport_failure
from bftslam.shutdown import stop_on_signals
from node.transport.zenoh_adapter import TransportError, run_router


def register(subparsers: Any) -> None:
    """Add the ``router`` subcommand."""
    p = subparsers.add_parser(
        "router",
        help="run a Zenoh router until SIGINT/SIGTERM",
        description="Run a Zenoh router, the rendezvous the swarm's processes connect to as "
        "clients, until SIGINT or SIGTERM.",
    )
    p.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable; default that one)",
    )
    p.add_argument("--config", metavar="F", help="zenoh JSON5 configuration file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the router on the main thread until SIGINT or SIGTERM."""
    listen = args.listen or ([] if args.config else ["tcp/127.0.0.1:7447"])

    def ready(zid: str) -> None:
        where = ", ".join(listen) if listen else f"the endpoints of {args.config}"
        print(f"router {zid} listening on {where} (Ctrl-C to stop)", flush=True)

    with stop_on_signals() as stop:
        try:
            run_router(listen, stop, config_file=args.config, on_ready=ready)
        except TransportError as exc:
            raise transport_failure(exc) from exc
    print("router stopped", flush=True)
    return 0
