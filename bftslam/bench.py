"""``make bench``: every speed target of the project, measured in one run and printed as ratios.

Targets (from the issues): incremental contract >= 100x the thesis-style reference on 2,000
proposals; ``contract replay`` >= 20,000 proposals/s on one core; Ed25519 block verification as
a share of raw libsodium verify; PGO time for 8 robots x 600 keyframes (batch and iSAM2); the
real-time factor of ``bftslam swarm`` (>= 20x) and of an in-process experiment run (>= 200x);
the wall time of the whole ``thesis`` experiment suite (< 10 minutes on 2 cores).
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
    """Real-time factor of one 8-robot in-process experiment run (2 Byzantine, constant:9),
    scored in secured mode: the configuration of ``bftslam experiment``."""
    from bftslam.experiment.single import run_one
    from bftslam.experiment.suite import RunSpec
    from simulator.scenario import default_scenario

    spec = RunSpec(
        suite="bench",
        study="byzantine",
        scenario=default_scenario(),
        robots=8,
        byzantine=2,
        attack="constant:9",
        seed=1,
        modes=("secured",),
        duration_s=duration,
    )
    outcome = run_one(spec)
    return {
        "duration_s": duration,
        "wall_s": outcome.wall_s,
        "sim_wall_s": outcome.sim_wall_s,
        "realtime_factor": duration / outcome.wall_s,
    }


def bench_thesis_suite(seeds: int = 5, duration: float | None = None) -> dict[str, Any]:
    """Wall time of the whole ``thesis`` suite on every core (``bftslam experiment thesis``)."""
    import dataclasses
    import os
    import tempfile
    from pathlib import Path

    from bftslam.experiment.runner import run_suite
    from bftslam.experiment.suite import load_suite

    suite = load_suite("thesis")
    if duration is not None:
        studies = tuple(dataclasses.replace(s, duration_s=duration) for s in suite.studies)
        suite = dataclasses.replace(suite, studies=studies)
    with tempfile.TemporaryDirectory() as tmp:
        result = run_suite(suite, Path(tmp), seeds=seeds, console=Console(stderr=True, quiet=True))
    runs = len(suite.runs(seeds))
    return {
        "seeds": seeds,
        "runs": runs,
        "jobs": os.cpu_count(),
        "failures": len(result.failures),
        "wall_s": result.wall_s,
        "duration_s": duration or suite.studies[0].duration_s,
    }


def _row(name: str, value: str, target: str, ok: bool | None) -> tuple[str, str, str, str]:
    verdict = "" if ok is None else ("[green]met[/]" if ok else "[red]missed[/]")
    return (name, value, target, verdict)


def run_all(
    quick: bool = False, skip_suite: bool = False
) -> tuple[list[tuple[str, str, str, str]], dict[str, Any]]:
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
        (
            "replay_sequential",
            lambda: bench_replay_throughput(10_000 if quick else 100_000, engine="sequential"),
        ),
        ("ed25519", lambda: bench_signature_verification(200 if quick else 500)),
        ("pgo", lambda: bench_pgo(robots=8, keyframes=150 if quick else 600)),
        ("inprocess", lambda: bench_inprocess(300.0 if quick else 2400.0)),
        ("swarm", lambda: bench_swarm(120.0 if quick else 600.0, 40.0)),
    ]
    if not skip_suite:
        steps.append(
            (
                "thesis_suite",
                lambda: bench_thesis_suite(1, 300.0) if quick else bench_thesis_suite(),
            )
        )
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
    for key in ("replay", "replay_no_covariance", "replay_sequential"):
        r = raw[key]
        label = "with" if r["covariance"] else "without"
        sequential = r["engine"] == "sequential"
        rows.append(
            _row(
                f"contract replay, {r['proposals']} proposals {label} covariance"
                + (", --engine sequential (a node's path)" if sequential else ""),
                f"{r['per_second']:,.0f}/s on one core ({r['per_wall_second']:,.0f}/s wall;"
                f" {r['triangles']:,} triangles)",
                "" if sequential else ">= 20,000/s",
                None if sequential else r["per_second"] >= 20_000,
            )
        )
    e = raw["ed25519"]
    rows.append(
        _row(
            "block verification (first sight) / raw libsodium verify",
            f"{e.get('ratio', float('nan')):.2f} ({e.get('repeat_blocks_per_s', 0):,.0f}/s"
            " for blocks seen before)",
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
    if "thesis_suite" in raw:
        t = raw["thesis_suite"]
        rows.append(
            _row(
                f"thesis suite, {t['seeds']} seeds ({t['runs']} runs of {t['duration_s']:.0f} s), "
                f"{t['jobs']} jobs",
                f"{t['wall_s'] / 60:.1f} min ({t['failures']} failed)",
                "< 10 min (5 seeds)",
                t["wall_s"] < 600 if t["seeds"] == 5 and t["duration_s"] >= 2400 else None,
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
    parser.add_argument(
        "--skip-suite", action="store_true", help="leave out the thesis suite (~10 minutes)"
    )
    args = parser.parse_args(argv)
    rows, raw = run_all(quick=args.quick, skip_suite=args.skip_suite)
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
