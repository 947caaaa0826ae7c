"""``bftslam dashboard --swarm NAME --connect tcp/127.0.0.1:7447``: serve the web dashboard.

Live: a Zenoh client subscribed to ``bftslam/<swarm>/**`` feeds the read model
(``dashboard.service.LiveFeed``). ``--mcap run.mcap`` serves a recording instead (no Zenoh).
The page is at ``http://HOST:PORT/``, the API under ``/api`` and its OpenAPI at ``/docs``.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bftslam.commands.zenoh_flags import add_zenoh_flags, transport_failure, zenoh_settings
from bftslam.errors import CliError

TOKEN_ENV = "BFTSLAM_DASHBOARD_TOKEN"


def register(subparsers: Any) -> None:
    """Add the ``dashboard`` subcommand."""
    p = subparsers.add_parser(
        "dashboard",
        help="serve the web dashboard (live or a recording)",
        description="Serve the web dashboard at http://HOST:PORT/ (REST API under /api, OpenAPI "
        "at /docs), live from a swarm over Zenoh or from a recording (--mcap).",
    )
    p.add_argument("--swarm", metavar="NAME", help="swarm id (required live)")
    add_zenoh_flags(p, mode_flag="--mode", mode_help="zenoh mode (default: client)")
    p.add_argument("--mcap", metavar="FILE", help="serve this recording instead of a live swarm")
    p.add_argument(
        "--genesis",
        metavar="FILE",
        help="the swarm's genesis: verify blocks, heads and statuses against it and keep state "
        "only for its robots (default: trust what arrives)",
    )
    p.add_argument("--host", default="127.0.0.1", help="HTTP address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="HTTP port (default 8000)")
    p.add_argument(
        "--token",
        default=os.environ.get(TOKEN_ENV),
        help=f'require this bearer token on /api, sent as "Authorization: Bearer TOKEN" '
        f"(default: ${TOKEN_ENV}; none)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Build the read model (live or from the recording) and serve until a signal."""
    from dashboard.app import Resource, create_app
    from dashboard.read_model import ReadModel
    from dashboard.service import LiveFeed, serve
    from node.keys import Keys

    if not 0 < args.port < 65536:
        raise CliError(f"--port must be 1..65535, got {args.port}")
    keys = None
    if args.swarm is not None:
        try:
            keys = Keys(args.swarm)
        except ValueError as exc:
            raise CliError(f"--swarm: {exc}") from exc
    genesis = None
    if args.genesis is not None:
        from node.errors import GenesisError
        from node.genesis import load_genesis

        try:
            genesis = load_genesis(args.genesis)
        except GenesisError as exc:
            raise CliError(f"--genesis: {exc}") from exc
        if keys is not None and keys.swarm != genesis.swarm:
            raise CliError(f"--genesis is swarm {genesis.swarm!r}, not {keys.swarm!r}")
    resources: tuple[Resource, ...] = ()
    closers: list[Callable[[], None]] = []
    if args.mcap is not None:
        path = Path(args.mcap)
        if not path.is_file():
            raise CliError(f"{path}: no such recording")
        try:
            model = ReadModel.from_mcap(path, args.swarm, genesis)
        except (OSError, ValueError) as exc:
            raise CliError(f"{path}: cannot read: {exc}") from exc
        print(f"serving {path}: {model.messages} messages, {len(model.node_ids())} nodes")
    else:
        if keys is None:
            raise CliError("--swarm is required (or --mcap to serve a recording)")
        if not args.connect and not args.listen and not args.zenoh_config:
            raise CliError("give --connect ENDPOINT (e.g. tcp/127.0.0.1:7447) or --zenoh-config")
        from node.transport.zenoh_adapter import TransportError, ZenohTransport

        try:
            settings = zenoh_settings(args, "client" if args.zenoh_config is None else None)
            transport = ZenohTransport(settings)  # fails now (one line) if no router answers
        except TransportError as exc:
            raise transport_failure(exc) from exc
        model = ReadModel(keys.swarm, genesis=genesis)
        live_keys = keys
        resources = (lambda: LiveFeed(transport, live_keys, model),)
        closers.append(transport.close)
        print(f"dashboard for swarm {keys.swarm} via {', '.join(args.connect) or 'zenoh config'}")
    app = create_app(model, token=args.token, resources=resources)
    print(f"open http://{args.host}:{args.port}/  (API docs: /docs)", flush=True)
    try:
        serve(app, args.host, args.port)
    finally:
        for close in closers:  # idempotent; covers a server that failed before its lifespan
            close()
    return 0
