"""The ``bftslam`` command line: one subcommand module per topic under ``bftslam.commands``.

Each command module exposes ``register(subparsers)`` which adds its parser and sets
``func(args) -> int`` as the handler; the module is named after its command, so a command line
naming one imports only that module (``contract replay`` then starts without gtsam, zenoh or
matplotlib), and any other (``--help``, a typo) registers them all. Errors meant for the user
are raised as ``CliError`` (a usage error, exit code 2) or ``RunFailure`` (the work failed,
exit code 1) and printed as one line ``bftslam: error: ...``; argparse's own usage errors exit
with 2 too (the table of exit codes is in ``bftslam.errors``).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import sys
from collections.abc import Sequence

from bftslam.errors import CliError

COMMAND_MODULES = (
    "bftslam.commands.contract",
    "bftslam.commands.keygen",
    "bftslam.commands.genesis",
    "bftslam.commands.access",
    "bftslam.commands.ledger",
    "bftslam.commands.router",
    "bftslam.commands.record",
    "bftslam.commands.evaluate",
    "bftslam.commands.node",
    "bftslam.commands.simulate",
    "bftslam.commands.swarm",
    "bftslam.commands.dashboard",
    "bftslam.commands.experiment",
    "bftslam.commands.calibrate",
)


def version() -> str:
    """The installed distribution's version (package metadata, i.e. pyproject.toml's)."""
    try:
        return importlib.metadata.version("bftslam")
    except importlib.metadata.PackageNotFoundError:  # a source tree that was never installed
        return "unknown (not installed)"


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Return the top-level parser with ``command``'s subcommand registered, or every one
    (``command`` ``None`` or not a command's name)."""
    parser = argparse.ArgumentParser(
        prog="bftslam",
        description="Byzantine fault-tolerant collaborative SLAM for robot swarms.",
        epilog="Exit codes: 0 success, 1 the work failed, 2 a usage error (see README.md).",
    )
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {version()}", help="print the version"
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = [m for m in COMMAND_MODULES if m.rsplit(".", 1)[1] == command] or COMMAND_MODULES
    for name in chosen:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except CliError as exc:
        print(f"bftslam: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:
        # The reader went away (e.g. ``| head``); not an error of ours.
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("bftslam: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
