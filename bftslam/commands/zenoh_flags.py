"""Shared ``--connect/--listen/--zenoh-mode/--zenoh-config`` flags of the networked commands."""

from __future__ import annotations

import argparse

from bftslam.errors import CliError, RunFailure
from node.transport.zenoh_adapter import (
    TransportError,
    ZenohConfigError,
    ZenohSettings,
    ZenohTransport,
)


def add_zenoh_flags(
    parser: argparse.ArgumentParser,
    default_mode: str | None = None,
    mode_flag: str = "--zenoh-mode",
    mode_help: str = "zenoh session mode (default: peer, or the config file's)",
) -> None:
    """Add the Zenoh flags to ``parser``; the mode lands in ``args.zenoh_mode`` whatever
    ``mode_flag`` is called (``record`` and ``dashboard`` have no other ``--mode``)."""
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
        mode_flag,
        dest="zenoh_mode",
        choices=("peer", "client"),
        default=default_mode,
        help=mode_help,
    )
    parser.add_argument("--zenoh-config", metavar="FILE", help="zenoh JSON5 configuration file")


def zenoh_settings(args: argparse.Namespace, default_mode: str | None = None) -> ZenohSettings:
    """``ZenohSettings`` from the flags; ``default_mode`` applies when no mode flag was given."""
    return ZenohSettings(
        mode=args.zenoh_mode or default_mode,  # type: ignore[arg-type]
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        config_file=args.zenoh_config,
    )


def transport_failure(exc: TransportError) -> CliError:
    """The command-line error for ``exc``: a usage error (exit 2) for a configuration zenoh
    refuses, a ``RunFailure`` (exit 1) for a session that cannot open (no router answers, an
    endpoint in use)."""
    if isinstance(exc, ZenohConfigError):
        return CliError(str(exc))
    return RunFailure(str(exc))


def open_transport(args: argparse.Namespace) -> ZenohTransport:
    """Open a Zenoh session from the flags; one-line ``CliError`` / ``RunFailure`` when it
    cannot (see ``transport_failure``)."""
    try:
        return ZenohTransport(zenoh_settings(args))
    except TransportError as exc:
        raise transport_failure(exc) from exc
    except ValueError as exc:
        raise CliError(str(exc)) from exc
