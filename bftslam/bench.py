"""``make bench``: every speed and scale target of the project, measured in one run.

``MEASUREMENTS`` is a list of small functions, one per target or group of figures; each takes
the ``BenchOptions`` and returns a ``Measured``: its raw figures (for the JSON file) and the
``Line`` s to print, each with its target and whether it was met. ``run`` prints a line when a
measurement starts and its lines as soon as it ends, and rewrites the JSON file of every figure
so far after each one (an interrupted run keeps what it measured). Add a target by adding a
function to ``MEASUREMENTS``. Nothing here is asserted: the numbers are for people and closing
notes, and a loaded machine shows up as missed targets (``uptime`` load is in the JSON).

Targets (issues): incremental contract >= 100x the thesis-style reference; ``contract replay``
>= 20,000 proposals/s as the wall time of the whole command; block verification against raw
libsodium; PGO times; in process >= 200x real time at 8 robots and CPU per robot-second at 64
robots <= 1.5x that at 8; ``bftslam swarm`` (one process per node) >= 40x real time at 8 robots,
>= 20x at 16 and >= 10x at 32 (``--scale``) with CPU and RSS per node; 0 out-of-range
deliveries per run; the demo's first validated loop closure on the dashboard within 180 s;
the ``thesis`` suite under 10 minutes on 2 cores; an honest node's RSS grows by <= 50 MB under
each flood of a Byzantine key (``bench_floods``; 120 s each in process, faster than a radio).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bftslam.bench_contract import bench_incremental_vs_reference, bench_replay_throughput
from bftslam.bench_floods import bench_floods
from bftslam.bench_ledger import bench_signature_verification
from bftslam.bench_pgo import bench_pgo


@dataclass(frozen=True)
class BenchOptions:
    """``quick``: small sizes (a smoke run); ``scale``: also 16 and 32 node processes."""

    quick: bool = False
    scale: bool = False
    skip_suite: bool = False


@dataclass(frozen=True)
class Line:
    """One printed figure: what, the value measured, its target, whether it was met."""

    name: str
    measured: str
    target: str = ""
    met: bool | None = None

    def text(self) -> str:
        verdict = "" if self.met is None else ("  [met]" if self.met else "  [MISSED]")
        target = f"  (target {self.target})" if self.target else ""
        return f"  {self.name}: {self.measured}{target}{verdict}"


@dataclass(frozen=True)
class Measured:
    """A measurement's raw figures and its lines."""

    figures: dict[str, Any]
    lines: list[Line] = field(default_factory=list)


# -- contract ---------------------------------------------------------------------------------


def measure_contract_speedup(opts: BenchOptions) -> Measured:
    """Incremental contract against the thesis-style O(n^3) reference."""
    c = bench_incremental_vs_reference(500 if opts.quick else 2000)
    return Measured(
        c,
        [
            Line(
                f"incremental contract vs reference ({c['proposals']} proposals)",
                f"{c['speedup']:.0f}x",
                ">= 100x",
                c["speedup"] >= 100,
            )
        ],
    )


def measure_replay_command(opts: BenchOptions) -> Measured:
    """``bftslam contract replay FILE`` as a user runs it: a new process, JSON in and out, on
    the stream of ``bench_replay_throughput`` (64 robots, 50 scenes, covariances)."""
    from bftslam.workloads import random_meetings

    n = 10_000 if opts.quick else 100_000
    proposals = random_meetings(n, robots=64, scenes=50, seed=2)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "proposals.jsonl"
        path.write_text("".join(json.dumps(p.to_dict()) + "\n" for p in proposals))
        argv = [sys.executable, "-m", "bftslam", "contract", "replay", str(path)]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        with open(Path(tmp) / "out.json", "wb") as out:
            subprocess.run(argv, stdout=out, check=True)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        size = (Path(tmp) / "out.json").stat().st_size
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    figures = {
        "proposals": n,
        "wall_s": wall,
        "cpu_s": cpu,
        "per_wall_second": n / wall,
        "per_cpu_second": n / cpu,
        "output_bytes": size,
    }
    return Measured(
        figures,
        [
            Line(
                f"contract replay, whole command, {n:,} proposals (64 robots, 50 scenes)",
                f"{n / wall:,.0f} proposals/s wall ({wall:.2f} s; {n / cpu:,.0f}/s of CPU)",
                ">= 20,000/s wall",
                n / wall >= 20_000,
            )
        ],
    )


def measure_replay_engines(opts: BenchOptions) -> Measured:
    """The replay functions in this process (parse + contract + JSON), per engine."""
    n = 10_000 if opts.quick else 100_000
    runs = {
        "batch": bench_replay_throughput(n),
        "batch_no_covariance": bench_replay_throughput(n, covariance=False),
        "sequential": bench_replay_throughput(n, engine="sequential"),
    }
    lines = [
        Line(
            f"replay in process, {key.replace('_', ' ')}",
            f"{r['per_second']:,.0f}/s of CPU ({r['per_wall_second']:,.0f}/s wall;"
            f" {r['triangles']:,} triangles)",
        )
        for key, r in runs.items()
    ]
    return Measured(runs, lines)


# -- ledger and maps ---------------------------------------------------------------------------


def measure_block_verification(opts: BenchOptions) -> Measured:
    """Ed25519 header verification against raw libsodium."""
    e = bench_signature_verification(200 if opts.quick else 500)
    return Measured(
        e,
        [
            Line(
                "block verification (first sight) / raw libsodium verify",
                f"{e.get('ratio', float('nan')):.2f} ({e.get('repeat_blocks_per_s', 0):,.0f}/s"
                " for blocks seen before)",
            )
        ],
    )


def measure_pgo(opts: BenchOptions) -> Measured:
    """PGO of 8 robots: batch LM, GNC and iSAM2."""
    p = bench_pgo(robots=8, keyframes=150 if opts.quick else 600)
    lines = [Line("PGO 8 robots, batch LM", f"{p['batch_lm_s']:.3f} s")]
    for key, label in (
        ("batch_gnc_s", "PGO 8 robots, batch GNC (TLS)"),
        ("isam2_total_s", "PGO 8 robots, iSAM2, all updates"),
    ):
        if key in p:
            lines.append(Line(label, f"{p[key]:.3f} s"))
    return Measured(dict(p), lines)


def measure_floods(opts: BenchOptions) -> Measured:
    """A Byzantine key floods one honest node in process (issue 12): RSS growth and CPU."""
    seconds = 10.0 if opts.quick else 120.0
    floods = bench_floods(seconds)
    lines = []
    for f in floods:
        lines.append(
            Line(
                f"flood {f['flood']}: honest RSS growth over {seconds:.0f} s in process"
                f" ({f['messages']:,} messages, {f['node_cpu_ms_per_message']:.2f} ms CPU each,"
                f" chain extends after: {f['chain_extends_after']})",
                f"{f['rss_growth_mb']:.1f} MB",
                "<= 50 MB",
                f["rss_growth_mb"] <= 50.0 and f["chain_extends_after"],
            )
        )
    return Measured({"floods": floods}, lines)


# -- in process --------------------------------------------------------------------------------


def bench_inprocess(duration: float = 2400.0, robots: int = 8) -> dict[str, Any]:
    """One in-process run of ``robots`` (the thesis arena tiled), a quarter of them Byzantine
    (constant:9), secured: wall and CPU seconds, real-time factor, CPU per robot-second and the
    out-of-range deliveries the nodes dropped."""
    from bftslam.inprocess import run_in_process
    from bftslam.run_config import RunConfig, last_ids
    from simulator.scenario import default_scenario
    from simulator.tiling import tiled_scenario

    byzantine = last_ids(robots, robots // 4)
    spec = RunConfig(
        scenario=tiled_scenario(default_scenario(), robots),
        byzantine=byzantine,
        attack="constant:9",
        duration_s=duration,
        seed=1,
    )
    start, cpu_start = time.perf_counter(), time.process_time()
    result = run_in_process(spec)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    out_of_range = sum(n.counters.get("dropped:out_of_range", 0) for n in result.nodes.values())
    return {
        "robots": robots,
        "duration_s": duration,
        "wall_s": wall,
        "cpu_s": cpu,
        "realtime_factor": duration / wall,
        "cpu_per_robot_second": cpu / (robots * duration),
        "out_of_range_deliveries": out_of_range,
    }


def measure_inprocess(opts: BenchOptions) -> Measured:
    """8 robots in process over the thesis's 2400 s (``bftslam experiment``'s configuration)."""
    i = bench_inprocess(300.0 if opts.quick else 2400.0)
    return Measured(
        i,
        [
            Line(
                f"in process, 8 robots, {i['duration_s']:.0f} s simulated",
                f"{i['realtime_factor']:.0f}x real time ({i['cpu_s']:.0f} s CPU)",
                ">= 200x",
                i["realtime_factor"] >= 200,
            ),
            _out_of_range_line("in process, 8 robots", i["out_of_range_deliveries"]),
        ],
    )


def measure_inprocess_scaling(opts: BenchOptions) -> Measured:
    """CPU per robot-second at 64 robots (arena tiled 4 x 2) against 8, same simulated time."""
    duration = 120.0 if opts.quick else 600.0
    small, large = bench_inprocess(duration, 8), bench_inprocess(duration, 64)
    ratio = large["cpu_per_robot_second"] / small["cpu_per_robot_second"]
    return Measured(
        {"robots_8": small, "robots_64": large, "ratio": ratio},
        [
            Line(
                f"in process, CPU per robot-second at 64 robots / at 8 ({duration:.0f} s)",
                f"{ratio:.2f} ({large['cpu_s']:.1f} s vs {small['cpu_s']:.1f} s of CPU)",
                "<= 1.5",
                ratio <= 1.5,
            ),
            _out_of_range_line("in process, 64 robots", large["out_of_range_deliveries"]),
        ],
    )


def _out_of_range_line(what: str, count: int, in_flight: int | None = None) -> Line:
    """Gossip a node refused as out of range; over Zenoh, ``in_flight`` of them were sent by
    a neighbour still subscribed and handled after the graph in which it left."""
    detail = "" if in_flight is None else f" ({in_flight:,} in flight as the sender left range)"
    return Line(f"{what}: out-of-range deliveries", f"{count:,}{detail}", "0", count == 0)


# -- node processes ----------------------------------------------------------------------------


class NodeSampler:
    """Samples the node processes that are children of this process (``/proc``, Linux) every
    ``period_s``: the last CPU seconds and the largest RSS and PSS (shared pages split among
    the processes that map them) seen of each; and the last CPU seconds of the other
    ``bftslam`` children by subcommand (``simulate``, ``record``, ``router``, ...)."""

    def __init__(self, period_s: float = 0.5) -> None:
        self.period_s = period_s
        self.cpu_s: dict[int, float] = {}
        self.rss_bytes: dict[int, int] = {}
        self.pss_bytes: dict[int, int] = {}
        self.other_cpu_s: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._tick = os.sysconf("SC_CLK_TCK")
        self._page = os.sysconf("SC_PAGE_SIZE")

    def __enter__(self) -> NodeSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        me = os.getpid()
        while not self._stop.wait(self.period_s):
            for entry in os.scandir("/proc"):
                if entry.name.isdigit():
                    self._sample(int(entry.name), me)

    def _sample(self, pid: int, parent: int) -> None:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            fields = stat[stat.rindex(")") + 2 :].split()
            if int(fields[1]) != parent:
                return
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            cpu = (int(fields[11]) + int(fields[12])) / self._tick
            if b"node" not in cmdline or b"--id" not in cmdline:
                if b"bftslam" in cmdline:
                    at = cmdline.index(b"bftslam") + 1
                    role = cmdline[at].decode() if at < len(cmdline) else "?"
                    self.other_cpu_s[pid] = (role, cpu)
                return
            rss = int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * self._page
            pss = _pss_bytes(pid)
        except (OSError, ValueError, IndexError):
            return  # gone meanwhile
        self.cpu_s[pid] = cpu
        self.rss_bytes[pid] = max(rss, self.rss_bytes.get(pid, 0))
        self.pss_bytes[pid] = max(pss, self.pss_bytes.get(pid, 0))

    def others(self) -> dict[str, float]:
        """CPU seconds of the other children, summed by subcommand."""
        by_role: dict[str, float] = {}
        for role, cpu in self.other_cpu_s.values():
            by_role[role] = by_role.get(role, 0.0) + cpu
        return dict(sorted(by_role.items()))


def _pss_bytes(pid: int) -> int:
    """Proportional set size of ``pid`` (``/proc/PID/smaps_rollup``; 0 when unreadable)."""
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
        if line.startswith("Pss:"):
            return int(line.split()[1]) * 1024
    return 0


def bench_swarm(
    duration: float = 600.0, speed: float = 40.0, robots: int = 8, scenario: str = "thesis"
) -> dict[str, Any]:
    """``bftslam swarm`` (one process per node over Zenoh) of ``robots`` asked for ``speed``:
    achieved real-time factor (the simulator only waits when ahead, so an overloaded machine
    shows up below ``speed``), CPU and RSS per node, out-of-range deliveries."""
    from bftslam.swarm import SwarmOptions, run_swarm

    with tempfile.TemporaryDirectory() as tmp, NodeSampler() as sampler:
        summary = run_swarm(
            SwarmOptions(
                robots=robots,
                byzantine=robots // 4,
                duration=duration,
                speed=speed,
                scenario=scenario,
                out=Path(tmp) / "swarm",
                seed=1,
                dashboard_port=None,
            )
        )
    wall = summary["wall_s"] or float("nan")
    cpu, rss = list(sampler.cpu_s.values()), list(sampler.rss_bytes.values())
    pss = list(sampler.pss_bytes.values())
    return {
        "robots": robots,
        "duration_s": duration,
        "requested_speed": speed,
        "realtime_factor": summary["realtime_factor"],
        "wall_s": wall,
        "rmse": summary["ape"]["rmse"],
        "nodes_sampled": len(cpu),
        "node_cpu_s_mean": sum(cpu) / len(cpu) if cpu else None,
        "node_cpu_share_mean": sum(cpu) / len(cpu) / wall if cpu else None,
        "node_rss_mb_mean": sum(rss) / len(rss) / 2**20 if rss else None,
        "node_rss_mb_max": max(rss) / 2**20 if rss else None,
        "nodes_rss_gb_total": sum(rss) / 2**30 if rss else None,
        "nodes_pss_gb_total": sum(pss) / 2**30 if pss else None,
        "node_cpu_ms_per_simulated_s": 1000 * sum(cpu) / len(cpu) / duration if cpu else None,
        "other_cpu_s": sampler.others(),
        "out_of_range_deliveries": summary.get("out_of_range_deliveries", 0),
        "out_of_range_in_flight": summary.get("out_of_range_in_flight", 0),
        "neighbour_changes": summary.get("dropped", {}).get("neighbour_changes", 0),
    }


SWARM_TARGETS = {8: 40.0, 16: 20.0, 32: 10.0}
"""Real-time factor each process swarm size must reach on 2 cores (issue 15)."""


def _measure_swarm_of(robots: int) -> Callable[[BenchOptions], Measured]:
    def measure(opts: BenchOptions) -> Measured:
        target = SWARM_TARGETS[robots]
        w = bench_swarm(120.0 if opts.quick else 600.0, 2 * target, robots)
        lines = [
            Line(
                f"bftslam swarm, {robots} node processes, asked for {2 * target:.0f}x",
                f"{w['realtime_factor']:.1f}x real time over {w['duration_s']:.0f} s simulated",
                f">= {target:.0f}x",
                w["realtime_factor"] >= target,
            )
        ]
        if w["nodes_sampled"]:
            lines.append(
                Line(
                    f"bftslam swarm, {robots} node processes: per node",
                    f"{w['node_cpu_share_mean']:.0%} of a core"
                    f" ({w['node_cpu_ms_per_simulated_s']:.1f} ms CPU per simulated s),"
                    f" RSS {w['node_rss_mb_mean']:.0f} MB (max {w['node_rss_mb_max']:.0f} MB;"
                    f" {w['nodes_rss_gb_total']:.1f} GB in all, PSS"
                    f" {w['nodes_pss_gb_total']:.1f} GB)",
                    "32 nodes within 10 GB" if robots == 32 else "",
                    w["nodes_rss_gb_total"] <= 10 if robots == 32 else None,
                )
            )
        lines.append(
            _out_of_range_line(
                f"bftslam swarm, {robots} robots",
                w["out_of_range_deliveries"],
                w["out_of_range_in_flight"],
            )
        )
        return Measured(w, lines)

    measure.__name__ = f"measure_swarm_{robots}"
    measure.__doc__ = f"The process swarm of {robots} robots (thesis scenario)."
    return measure


def bench_demo_first_validated(timeout_s: float = 600.0) -> dict[str, Any]:
    """``bftslam swarm`` with its defaults (``make swarm``; the dashboard on a free port):
    wall seconds from the command to the dashboard's first validated loop closure (REST API,
    polled every second), then the run is interrupted."""
    from bftslam.swarm import free_port

    port = free_port()
    base = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as tmp:
        argv = [sys.executable, "-m", "bftslam", "swarm", "--port", str(port), "--out", tmp]
        start = time.monotonic()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        first: float | None = None
        sim_t: float | None = None
        validated = 0
        try:
            while proc.poll() is None and time.monotonic() - start < timeout_s:
                try:
                    if (validated := _validated(base)) > 0:
                        first = time.monotonic() - start
                        sim_t = _get(f"{base}/healthz").get("sim_t")
                        break
                except (OSError, ValueError, KeyError, TypeError):
                    pass  # not up yet
                time.sleep(1.0)
        finally:
            proc.send_signal(2)  # SIGINT: the launcher finishes the run and stops everything
            try:
                proc.wait(300)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return {"first_validated_wall_s": first, "sim_t": sim_t, "validated": validated}


def _get(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=5) as response:
        return json.load(response)


def _validated(base: str) -> int:
    """The most validated loop closures any node's contract holds, as the dashboard shows."""
    nodes = _get(f"{base}/api/nodes")
    return max(
        (_get(f"{base}/api/nodes/{n['id']}/loop-closures")["counts"]["validated"] for n in nodes),
        default=0,
    )


def measure_demo(opts: BenchOptions) -> Measured:
    """``make swarm``'s first validated loop closure on the dashboard."""
    d = bench_demo_first_validated()
    first = d["first_validated_wall_s"]
    return Measured(
        d,
        [
            Line(
                "make swarm (demo defaults): first validated loop closure on the dashboard",
                "none seen"
                if first is None
                else f"{first:.0f} s after the command (simulated t = {d['sim_t']:.0f} s)",
                "<= 180 s",
                first is not None and first <= 180,
            )
        ],
    )


# -- suites ------------------------------------------------------------------------------------


def bench_thesis_suite(seeds: int = 5, duration: float | None = None) -> dict[str, Any]:
    """Wall time of the whole ``thesis`` suite on every core (``bftslam experiment thesis``)."""
    from rich.console import Console

    from bftslam.experiment.runner import run_suite
    from bftslam.experiment.suite import load_suite

    suite = load_suite("thesis")
    if duration is not None:
        studies = tuple(dataclasses.replace(s, duration_s=duration) for s in suite.studies)
        suite = dataclasses.replace(suite, studies=studies)
    with tempfile.TemporaryDirectory() as tmp:
        result = run_suite(suite, Path(tmp), seeds=seeds, console=Console(stderr=True, quiet=True))
    return {
        "seeds": seeds,
        "runs": len(suite.runs(seeds)),
        "jobs": os.cpu_count(),
        "failures": len(result.failures),
        "wall_s": result.wall_s,
        "duration_s": duration or suite.studies[0].duration_s,
    }


def measure_thesis_suite(opts: BenchOptions) -> Measured:
    """The whole thesis suite (5 seeds; quick: 1 seed of 300 s)."""
    t = bench_thesis_suite(1, 300.0) if opts.quick else bench_thesis_suite()
    full = t["seeds"] == 5 and t["duration_s"] >= 2400
    return Measured(
        t,
        [
            Line(
                f"thesis suite, {t['seeds']} seeds ({t['runs']} runs of {t['duration_s']:.0f} s),"
                f" {t['jobs']} jobs",
                f"{t['wall_s'] / 60:.1f} min ({t['failures']} failed)",
                "< 10 min (5 seeds)",
                t["wall_s"] < 600 if full else None,
            )
        ],
    )


Measurement = Callable[[BenchOptions], Measured]

MEASUREMENTS: list[tuple[str, Measurement]] = [
    ("contract_speedup", measure_contract_speedup),
    ("replay_command", measure_replay_command),
    ("replay_engines", measure_replay_engines),
    ("block_verification", measure_block_verification),
    ("pgo", measure_pgo),
    ("floods", measure_floods),
    ("inprocess", measure_inprocess),
    ("inprocess_scaling", measure_inprocess_scaling),
    ("swarm_8", _measure_swarm_of(8)),
    ("swarm_16", _measure_swarm_of(16)),
    ("swarm_32", _measure_swarm_of(32)),
    ("demo", measure_demo),
    ("thesis_suite", measure_thesis_suite),
]
"""Every measurement, in the order ``make bench`` runs them."""

SCALE_ONLY = frozenset({"swarm_16", "swarm_32"})
"""Run only with ``--scale``: 16 and 32 node processes need several GB."""


def selected(opts: BenchOptions, only: list[str] | None) -> list[tuple[str, Measurement]]:
    """The measurements ``opts`` (and ``--only``) ask for."""
    chosen = []
    for name, measure in MEASUREMENTS:
        if only is not None:
            if name in only:
                chosen.append((name, measure))
        elif not (name in SCALE_ONLY and not opts.scale) and not (
            name == "thesis_suite" and opts.skip_suite
        ):
            chosen.append((name, measure))
    return chosen


def run(
    opts: BenchOptions,
    json_path: Path,
    only: list[str] | None = None,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the chosen measurements; print each one's lines as it ends; keep ``json_path`` up
    to date. Returns the JSON document."""
    document: dict[str, Any] = {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "options": dataclasses.asdict(opts),
        "cpus": os.cpu_count(),
        "measurements": {},
    }
    chosen = selected(opts, only)
    for number, (name, measure) in enumerate(chosen, start=1):
        load = os.getloadavg()[0]
        echo(f"[{number}/{len(chosen)}] {name}: {(measure.__doc__ or '').splitlines()[0]}")
        start = time.perf_counter()
        try:
            measured = measure(opts)
        except Exception as exc:  # one broken measurement must not lose the others
            measured = Measured(
                {"error": f"{type(exc).__name__}: {exc}"}, [Line(name, f"failed: {exc}")]
            )
        took = time.perf_counter() - start
        for line in measured.lines:
            echo(line.text())
        echo(f"  ({took:.0f} s; load {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end)")
        document["measurements"][name] = {
            "figures": measured.figures,
            "lines": [vars(line) for line in measured.lines],
            "seconds": took,
            "load_start": load,
            "load_end": os.getloadavg()[0],
        }
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(document, indent=2, default=str) + "\n")
    missed = [
        line.name
        for m in document["measurements"].values()
        for line in (Line(**d) for d in m["lines"])
        if line.met is False
    ]
    echo(
        f"figures in {json_path}; {len(missed)} target(s) missed"
        + (f": {missed}" if missed else "")
    )
    return document


def main(argv: list[str] | None = None) -> int:
    """Command line of ``python -m bftslam.bench`` (``make bench``)."""
    parser = argparse.ArgumentParser(prog="python -m bftslam.bench", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    parser.add_argument(
        "--scale", action="store_true", help="also the 16- and 32-robot process swarms"
    )
    parser.add_argument(
        "--skip-suite", action="store_true", help="leave out the thesis suite (~10 minutes)"
    )
    parser.add_argument(
        "--only",
        metavar="NAMES",
        help=f"comma-separated measurements: {', '.join(n for n, _ in MEASUREMENTS)}",
    )
    parser.add_argument(
        "--json",
        metavar="FILE",
        type=Path,
        default=None,
        help="the figures' JSON file (default runs/bench-<date-time>.json)",
    )
    args = parser.parse_args(argv)
    only = args.only.split(",") if args.only else None
    unknown = sorted(set(only or ()) - {n for n, _ in MEASUREMENTS})
    if unknown:
        parser.error(f"unknown measurement(s): {', '.join(unknown)}")
    opts = BenchOptions(quick=args.quick, scale=args.scale, skip_suite=args.skip_suite)
    path = args.json or Path("runs") / f"bench-{time.strftime('%Y%m%d-%H%M%S')}.json"
    run(opts, path, only, echo=lambda text: print(text, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
