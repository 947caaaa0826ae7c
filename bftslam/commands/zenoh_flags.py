"""Shared ``--connect/--listen/--zenoh-mode/--zenoh-config`` flags of the networked commands."""

from __future__ import annotations

import argparse

from bftslam.errors import CliError
from node.transport.zenoh_adapter import TransportError, ZenohSettings, ZenohTransport


def add_zenoh_flags(parser: argparse.ArgumentParser, default_mode: str | None = None) -> None:
    """Add the Zenoh flags to ``parser``."""
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint to listen on (repeatable)",
    )
    parser.add_argument(
        "--zenoh-mode",
        choices=("peer", "client"),
        default=default_mode,
        help="zenoh session mode (default: peer, or the config file's)",
    )
    parser.add_argument("--zenoh-config", metavar="FILE", help="zenoh JSON5 configuration file")


def open_transport(args: argparse.Namespace) -> ZenohTransport:
    """Open a Zenoh session from the flags; one-line ``CliError`` when it cannot."""
    try:
        settings = ZenohSettings(
            mode=args.zenoh_mode,
            listen=tuple(args.listen),
            connect=tuple(args.connect),
            config_file=args.zenoh_config,
        )
        return ZenohTransport(settings)
    except (TransportError, ValueError) as exc:
        raise CliError(str(exc)) from exc
