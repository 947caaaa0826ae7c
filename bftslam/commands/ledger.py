"""``bftslam ledger verify DB --genesis G``: re-check a node's stored chain."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from bftslam.errors import CliError
from node.errors import GenesisError, StoreCorrupted, StoreError
from node.genesis import load_genesis
from node.store import BlockStore


def register(subparsers: Any) -> None:
    """Add the ``ledger`` subcommand group."""
    p = subparsers.add_parser(
        "ledger",
        help="inspect a node's ledger store",
        description="Inspect a node's ledger store (the SQLite file in its data directory).",
    )
    sub = p.add_subparsers(dest="ledger_command", required=True, metavar="ACTION")
    v = sub.add_parser(
        "verify",
        help="re-check every signature, hash and state root",
        description="Re-check a node's stored chain against the genesis: every block's "
        "signature, hash and consensus rules, and every state root by re-executing the "
        "transactions. Prints one line, ok or the first bad block (then exits with 1).",
    )
    v.add_argument("db", metavar="DB", help="the node's SQLite store")
    v.add_argument("--genesis", required=True, metavar="G", help="the swarm's genesis file")
    v.set_defaults(func=run_verify)


def run_verify(args: argparse.Namespace) -> int:
    """Print a one-line verdict; exit 1 on any fault in the store, 2 on bad input."""
    try:
        genesis = load_genesis(args.genesis)
    except GenesisError as exc:
        raise CliError(str(exc)) from exc
    db = Path(args.db)
    if not db.is_file():
        raise CliError(f"{db}: no such file")
    try:
        with BlockStore(db, genesis) as store:
            verdict = store.verify()
    except StoreCorrupted as exc:
        print(f"fault: {exc}")
        return 1
    except StoreError as exc:
        raise CliError(str(exc)) from exc
    if verdict.fault is not None:
        f = verdict.fault
        detail = f" ({f.detail})" if f.detail else ""
        print(f"fault: {db}: first bad block at height {f.height}: {f.reason}{detail}")
        return 1
    ledger = verdict.ledger
    head = ledger.head
    print(
        f"ok: {ledger.block_count} blocks, head {head.height} {head.hash.hex()[:8]}, "
        f"state root {ledger.state.state_root().hex()[:8]}"
    )
    return 0
