"""``make bench``: every speed target of the project, measured in one run and printed as ratios.

Targets (from the issues): incremental contract >= 100x the thesis-style reference on 2,000
proposals; ``contract replay`` >= 20,000 proposals/s on one core; Ed25519 block verification as
a share of raw libsodium verify; PGO time for 8 robots x 600 keyframes (batch and iSAM2); the
real-time factor of ``bftslam swarm`` (>= 20x) and of an in-process run (>= 200x).
Nothing here is asserted; the numbers are for people and closing notes.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from rich.console import Console
from rich.table import Table

from bftslam.bench_contract import bench_incremental_vs_reference, bench_replay_throughput
from bftslam.bench_ledger import bench_signature_verification
from bftslam.bench_pgo import bench_pgo


def bench_swarm(duration: float = 600.0, speed: float = 40.0) -> dict[str, Any]:
    """Real-time factor of ``bftslam swarm`` (8 processes over Zenoh) asked to run at ``speed``.

    The simulator only waits when it is ahead of ``speed``, so an overloaded machine shows up as
    an achieved factor below ``speed``.
    """
    import tempfile
    from pathlib import Path

    from bftslam.swarm import SwarmOptions, run_swarm

    with tempfile.TemporaryDirectory() as tmp:
        summary = run_swarm(
            SwarmOptions(
                duration=duration, speed=speed, out=Path(tmp) / "swarm", seed=1, dashboard_port=None
            )
        )
    return {
        "duration_s": duration,
        "requested_speed": speed,
        "realtime_factor": summary["realtime_factor"],
        "rmse": summary["ape"]["rmse"],
    }


def bench_inprocess(duration: float = 2400.0) -> dict[str, Any]:
    """Real-time factor of one 8-robot in-process run (same code on the in-memory bus)."""
    from bftslam.inprocess import SwarmSpec, run_in_process
    from simulator.scenario import default_scenario

    spec = SwarmSpec(
        default_scenario(), byzantine=(6, 7), attack="constant:9", seed=1, duration_s=duration
    )
    result = run_in_process(spec)
    return {
        "duration_s": duration,
        "wall_s": result.wall_s,
        "realtime_factor": result.realtime_factor,
    }


def _row(name: str, value: str, target: str, ok: bool | None) -> tuple[str, str, str, str]:
    verdict = "" if ok is None else ("[green]met[/]" if ok else "[red]missed[/]")
    return (name, value, target, verdict)


def run_all(quick: bool = False) -> tuple[list[tuple[str, str, str, str]], dict[str, Any]]:
    """Run every benchmark; return table rows and the raw results."""
    raw: dict[str, Any] = {}
    rows = []
    steps: list[tuple[str, Callable[[], dict[str, Any]]]] = [
        ("contract_speedup", lambda: bench_incremental_vs_reference(500 if quick else 2000)),
        ("replay", lambda: bench_replay_throughput(10_000 if quick else 100_000)),
        (
            "replay_no_covariance",
            lambda: bench_replay_throughput(10_000 if quick else 100_000, covariance=False),
        ),
        ("ed25519", lambda: bench_signature_verification(200 if quick else 500)),
        ("pgo", lambda: bench_pgo(robots=8, keyframes=150 if quick else 600)),
        ("inprocess", lambda: bench_inprocess(300.0 if quick else 2400.0)),
        ("swarm", lambda: bench_swarm(120.0 if quick else 600.0, 40.0)),
    ]
    console = Console(stderr=True)
    for name, step in steps:
        with console.status(f"benchmark: {name}"):
            raw[name] = step()
    c = raw["contract_speedup"]
    rows.append(
        _row(
            f"incremental vs reference ({c['proposals']} proposals)",
            f"{c['speedup']:.0f}x",
            ">= 100x",
            c["speedup"] >= 100,
        )
    )
    for key in ("replay", "replay_no_covariance"):
        r = raw[key]
        label = "with" if r["covariance"] else "without"
        rows.append(
            _row(
                f"contract replay, {r['proposals']} proposals {label} covariance",
                f"{r['per_second']:,.0f}/s ({r['triangles']:,} triangles)",
                ">= 20,000/s",
                r["per_second"] >= 20_000,
            )
        )
    e = raw["ed25519"]
    rows.append(
        _row(
            "block verification / raw libsodium verify",
            f"{e.get('ratio', float('nan')):.2f}",
            "share",
            None,
        )
    )
    p = raw["pgo"]
    rows.append(_row("PGO 8 robots, batch LM", f"{p['batch_lm_s']:.3f} s", "", None))
    for key, label in (
        ("batch_gnc_s", "PGO batch GNC (TLS)"),
        ("isam2_total_s", "PGO iSAM2, all updates"),
    ):
        if key in p:
            rows.append(_row(label, f"{p[key]:.3f} s", "", None))
    i = raw["inprocess"]
    rows.append(
        _row(
            f"in-process 8 robots, {i['duration_s']:.0f} s simulated",
            f"{i['realtime_factor']:.0f}x real time",
            ">= 200x",
            i["realtime_factor"] >= 200,
        )
    )
    w = raw["swarm"]
    rows.append(
        _row(
            f"bftslam swarm, 8 node processes, asked for {w['requested_speed']:.0f}x",
            f"{w['realtime_factor']:.1f}x real time",
            ">= 20x",
            w["realtime_factor"] >= 20,
        )
    )
    return rows, raw


def main(argv: list[str] | None = None) -> int:
    """Print the benchmark table (and ``--json`` raw results)."""
    parser = argparse.ArgumentParser(prog="python -m bftslam.bench")
    parser.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    parser.add_argument("--json", metavar="FILE", help="also write raw results as JSON")
    args = parser.parse_args(argv)
    rows, raw = run_all(quick=args.quick)
    table = Table(title="bftslam benchmarks (one run on this machine)")
    for column in ("benchmark", "measured", "target", ""):
        table.add_column(column)
    for row in rows:
        table.add_row(*row)
    Console().print(table)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(raw, fh, indent=2, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
