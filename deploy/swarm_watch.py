"""The ``swarm`` compose service: wait for the dashboard, then print one progress line a while.

``docker compose up swarm`` starts every service this one depends on and shows its output:
where to open the dashboard, then simulated time, chain heights, head agreement, the loop
closures (validated / pending / refused) in the freshest full status of any node, and reputations
from the dashboard's REST API. Standard library only; stops on SIGTERM or SIGINT.

    python3 swarm_watch.py [--url http://dashboard:8000] [--every 10] [--public URL]
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import urllib.error
import urllib.request
from typing import Any


def get(url: str) -> Any:
    """GET a JSON document (raises ``OSError`` or ``ValueError`` when it cannot)."""
    with urllib.request.urlopen(url, timeout=5) as response:
        return json.load(response)


def progress(base: str) -> str:
    """One line from ``/healthz``, ``/api/consensus``, ``/api/reputation`` (``*``: Byzantine)."""
    health = get(f"{base}/healthz")
    consensus = get(f"{base}/api/consensus")
    line = f"t={health.get('sim_t') or 0:.0f} s  nodes {consensus['nodes']}"
    if consensus["nodes"]:
        agree = "agree" if consensus["heads_agree"] else "differ"
        line += f"  heights {consensus['min_height']}-{consensus['max_height']}  heads {agree}"
        counts = freshest_loop_closures(base, consensus.get("heads") or [])
        if counts is not None:
            line += (
                f"  loop closures {counts['validated']} validated"
                f" {counts['pending']} pending {counts['refused']} refused"
            )
    try:
        reputation = get(f"{base}/api/reputation")
    except (OSError, ValueError):
        return line
    entries = reputation.get("entries") if isinstance(reputation, dict) else None
    if isinstance(entries, list) and entries:
        line += "  reputation " + " ".join(
            f"{e['robot']}{'*' if e.get('byzantine') else ''}:{e['reputation']}" for e in entries
        )
    return line


def freshest_loop_closures(base: str, heads: list[dict[str, Any]]) -> dict[str, int] | None:
    """The loop-closure counts of the node whose full status is the most recent (the counts
    come with a node's full status, which is published less often than its head)."""
    best: tuple[float, dict[str, int]] | None = None
    for head in heads:
        try:
            doc = get(f"{base}/api/nodes/{head['node']}/loop-closures")
        except (OSError, ValueError, KeyError, TypeError):
            continue
        t = doc.get("t")
        if isinstance(t, int | float) and (best is None or t > best[0]):
            best = (float(t), doc["counts"])
    return None if best is None else best[1]


def main(argv: list[str] | None = None) -> int:
    """Wait for the dashboard, announce it, then print progress until a signal."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--url", default="http://dashboard:8000", help="dashboard inside the network")
    p.add_argument(
        "--public", default="http://localhost:8000/", help="the address to tell the user"
    )
    p.add_argument("--every", type=float, default=10.0, help="seconds between lines")
    args = p.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    announced = False
    while not stop.is_set():
        try:
            line = progress(args.url.rstrip("/"))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            line = f"waiting for the dashboard at {args.url} ({exc.__class__.__name__})"
        else:
            if not announced:
                print(f"swarm up: open {args.public} (REST API under /api, docs at /docs)")
                announced = True
        print(line, flush=True)
        stop.wait(args.every)
    return 0


if __name__ == "__main__":
    sys.exit(main())
