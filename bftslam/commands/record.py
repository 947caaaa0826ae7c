"""``bftslam record --out run.mcap --swarm NAME --connect tcp/127.0.0.1:7447``: record a run.

Subscribes to ``bftslam/<swarm>/**`` and writes every message to MCAP (``bftslam.recorder``)
until SIGINT or SIGTERM (or ``--duration``), then finishes the file and prints a summary line.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from bftslam.commands.zenoh_flags import add_zenoh_flags, transport_failure, zenoh_settings
from bftslam.errors import CliError
from bftslam.recorder import Recorder
from bftslam.shutdown import stop_on_signals
from node.transport.zenoh_adapter import TransportError, ZenohTransport


def register(subparsers: Any) -> None:
    """Add the ``record`` subcommand."""
    p = subparsers.add_parser(
        "record",
        help="record a swarm's messages to an MCAP file",
        description="Subscribe to bftslam/<swarm>/** and write every message to an MCAP file "
        "until SIGINT or SIGTERM (or --duration), then finish the file and print a summary.",
    )
    p.add_argument("--out", required=True, metavar="FILE", help="MCAP file to write")
    p.add_argument("--swarm", required=True, metavar="NAME", help="swarm id (genesis)")
    add_zenoh_flags(
        p, mode_flag="--mode", mode_help="zenoh mode (default: peer, or the config file's)"
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S wall seconds")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Record until a signal; print the summary line."""
    out = Path(args.out)
    if out.exists() and not args.force:
        raise CliError(f"{out}: already exists (use --force to overwrite)")
    if args.duration is not None and args.duration <= 0:
        raise CliError(f"--duration must be > 0, got {args.duration}")
    try:
        recorder = Recorder(args.swarm, out)
    except ValueError as exc:
        raise CliError(f"--swarm: {exc}") from exc
    settings = zenoh_settings(args)
    with stop_on_signals() as stop:
        try:
            transport = ZenohTransport(settings)
        except TransportError as exc:
            raise transport_failure(exc) from exc
        try:
            try:
                recorder.start()
            except OSError as exc:
                raise CliError(f"{out}: cannot write: {exc.strerror or exc}") from exc
            transport.subscribe(recorder.key_expr, recorder.on_sample)
            print(f"recording {recorder.key_expr} -> {out} (Ctrl-C to stop)", flush=True)
            stop.wait(args.duration)
        finally:
            transport.close()
            if recorder.started:
                summary = recorder.stop()
                print(summary.line(), flush=True)
    return 0
