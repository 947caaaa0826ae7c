"""Figures of an experiment in the thesis's style, from its result rows (matplotlib, Agg).

``write_figures(rows, out)`` writes what the rows allow, into ``out/figures/``:

- ``rmse_box.png``: RMSE box plots per Byzantine count, one panel per attack, one box per mode;
- ``ape_stats.png``: APE RMSE / mean / max bars per Byzantine count and mode (seed means);
- ``approved_share.png``: share of proposals the contract validated against Byzantine count;
- ``reputation.png``: mean reputation per honest and per Byzantine robot (secured);
- ``security_levels.png``: share of validated loop closures per security level;
- ``trajectories.png``: the observer's map with the most Byzantines, secured vs unsecured
  (seed 1, from ``runs/<id>/maps.json``), ground truth dashed;
- ``collusion.png`` / ``chance_triangles.png``: validated Byzantine loop closures per threshold
  and Byzantine count (colluders; independent attackers);
- ``scale.png``: RMSE and wall time against the number of robots.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from bftslam.experiment.results import select
from contracts.se2 import Pose2
from runfiles.ape import ape

MODE_ORDER = ("deadreckoning", "unsecured", "gnc", "contract-only", "secured")
MODE_COLOURS = {
    "deadreckoning": "#7f7f7f",
    "unsecured": "#d62728",
    "gnc": "#ff7f0e",
    "contract-only": "#1f77b4",
    "secured": "#2ca02c",
}
Row = Mapping[str, Any]


def _save(fig: Any, path: Path) -> Path:
    """Lay out, write (110 dpi) and close ``fig``; return ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [float(v) for v in values if v is not None]
    return statistics.fmean(vals) if vals else None


def write_figures(rows: Sequence[Row], out: Path) -> list[Path]:
    """Write every figure the rows support; return their paths."""
    folder = out / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    byz_rows = select(rows, study="byzantine")
    for make in (
        lambda: _rmse_box(byz_rows, folder / "rmse_box.png"),
        lambda: _ape_stats(byz_rows, folder / "ape_stats.png"),
        lambda: _approved_share(byz_rows, folder / "approved_share.png"),
        lambda: _reputation(byz_rows, folder / "reputation.png"),
        lambda: _security_levels(rows, folder / "security_levels.png"),
        lambda: _trajectories(byz_rows, out, folder / "trajectories.png"),
        lambda: _collusion(select(rows, study="collusion"), folder / "collusion.png"),
        lambda: _collusion(select(rows, study="chance"), folder / "chance_triangles.png"),
        lambda: _scale(select(rows, study="scale"), folder / "scale.png"),
    ):
        path = make()
        if path is not None:
            written.append(path)
    return written


def _modes(rows: Sequence[Row]) -> list[str]:
    present = {r["mode"] for r in rows}
    return [m for m in MODE_ORDER if m in present]


def _attacks(rows: Sequence[Row]) -> list[str]:
    return sorted({r["attack"] for r in rows if r["attack"] != "none"}) or ["none"]


def _counts(rows: Sequence[Row]) -> list[int]:
    return sorted({int(r["byzantine"]) for r in rows})


def _for_attack(rows: Sequence[Row], attack: str) -> list[Row]:
    """Rows of ``attack`` plus the honest (0 Byzantine) rows, which every attack shares."""
    return [r for r in rows if r["attack"] in (attack, "none")]


def _rmse_box(rows: Sequence[Row], path: Path) -> Path | None:
    if not rows:
        return None
    attacks, modes, counts = _attacks(rows), _modes(rows), _counts(rows)
    fig, axes = plt.subplots(1, len(attacks), figsize=(6.5 * len(attacks), 4.2), squeeze=False)
    width = 0.8 / len(modes)
    for ax, attack in zip(axes[0], attacks, strict=True):
        subset = _for_attack(rows, attack)
        for j, mode in enumerate(modes):
            data = [
                [
                    r["rmse"]
                    for r in subset
                    if r["mode"] == mode and r["byzantine"] == c and r["rmse"] is not None
                ]
                for c in counts
            ]
            positions = [i + (j - (len(modes) - 1) / 2) * width for i in range(len(counts))]
            keep = [(p, d) for p, d in zip(positions, data, strict=True) if d]
            if not keep:
                continue
            box = ax.boxplot(
                [d for _, d in keep],
                positions=[p for p, _ in keep],
                widths=width * 0.9,
                patch_artist=True,
                manage_ticks=False,
            )
            for patch in box["boxes"]:
                patch.set_facecolor(MODE_COLOURS[mode])
                patch.set_alpha(0.75)
            ax.plot([], [], color=MODE_COLOURS[mode], lw=6, label=mode)
        ax.set_xticks(range(len(counts)), [str(c) for c in counts])
        ax.set_yscale("log")
        ax.set_xlabel("Byzantine robots")
        ax.set_ylabel("APE RMSE of honest robots (m)")
        ax.set_title(f"attack {attack}")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def _ape_stats(rows: Sequence[Row], path: Path) -> Path | None:
    if not rows:
        return None
    modes, counts = _modes(rows), _counts(rows)
    stats = ("rmse", "mean", "max")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), squeeze=False)
    width = 0.8 / len(modes)
    for ax, stat in zip(axes[0], stats, strict=True):
        for j, mode in enumerate(modes):
            values = [
                _mean([r[stat] for r in rows if r["mode"] == mode and r["byzantine"] == c])
                for c in counts
            ]
            xs = [i + (j - (len(modes) - 1) / 2) * width for i in range(len(counts))]
            ax.bar(
                xs,
                [v if v is not None else 0.0 for v in values],
                width * 0.95,
                color=MODE_COLOURS[mode],
                label=mode,
            )
        ax.set_xticks(range(len(counts)), [str(c) for c in counts])
        ax.set_yscale("log")
        ax.set_xlabel("Byzantine robots")
        ax.set_ylabel(f"APE {stat} (m), mean over seeds and attacks")
        ax.grid(True, axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    return _save(fig, path)


def _approved_share(rows: Sequence[Row], path: Path) -> Path | None:
    secured = [r for r in rows if r["mode"] == "secured"]
    if not secured:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for attack in _attacks(secured):
        subset = _for_attack(secured, attack)
        counts = _counts(subset)
        means = [
            _mean([r["approved_share"] for r in subset if r["byzantine"] == c]) for c in counts
        ]
        ax.plot(counts, [m if m is not None else float("nan") for m in means], "o-", label=attack)
    ax.set_xlabel("Byzantine robots")
    ax.set_ylabel("validated / proposed loop closures")
    ax.set_ylim(0, 1)
    ax.grid(True, alpha=0.3)
    ax.legend()
    return _save(fig, path)


def _reputation(rows: Sequence[Row], path: Path) -> Path | None:
    secured = [r for r in rows if r["mode"] == "secured"]
    if not secured:
        return None
    counts = _counts(secured)
    honest, byz = [], []
    for c in counts:
        subset = [r for r in secured if r["byzantine"] == c]
        robots = subset[0]["robots"]
        honest.append(_mean([r["honest_reputation"] / (robots - c) for r in subset]) or 0.0)
        byz.append(_mean([r["byzantine_reputation"] / c for r in subset]) or 0.0 if c else 0.0)
    fig, ax = plt.subplots(figsize=(6, 4))
    xs = range(len(counts))
    ax.bar([x - 0.2 for x in xs], honest, 0.4, color="#1f77b4", label="per honest robot")
    ax.bar([x + 0.2 for x in xs], byz, 0.4, color="#d62728", label="per Byzantine robot")
    ax.set_xticks(list(xs), [str(c) for c in counts])
    ax.set_xlabel("Byzantine robots")
    ax.set_ylabel("reputation (sum of security levels)")
    ax.legend()
    ax.grid(True, axis="y", alpha=0.3)
    return _save(fig, path)


def _security_levels(rows: Sequence[Row], path: Path) -> Path | None:
    source = select(rows, study="security_levels", mode="secured") or select(
        rows, study="byzantine", mode="secured", byzantine=0
    )
    totals: dict[int, int] = {}
    for r in source:
        for level, count in (r.get("security_levels") or {}).items():
            totals[int(level)] = totals.get(int(level), 0) + int(count)
    if not totals:
        return None
    levels = sorted(totals)
    whole = sum(totals.values())
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.bar([str(lv) for lv in levels], [totals[lv] / whole for lv in levels], color="#2ca02c")
    ax.set_xlabel("security level (distinct robot sets)")
    ax.set_ylabel("share of validated loop closures")
    study = source[0]["study"]
    ax.set_title(f"{study}: {len(source)} runs")
    ax.grid(True, axis="y", alpha=0.3)
    return _save(fig, path)


def _trajectories(rows: Sequence[Row], out: Path, path: Path) -> Path | None:
    candidates = [r for r in rows if r["seed"] == 1 and r["mode"] in ("secured", "unsecured")]
    if not candidates:
        return None
    worst = max(int(r["byzantine"]) for r in candidates)
    attack = sorted({r["attack"] for r in candidates if r["byzantine"] == worst})[0]
    run_ids = sorted(
        p.name
        for p in (out / "runs").glob(
            f"byzantine-*-b{worst}-{attack.replace(':', '').replace('.', 'p')}-*-s1"
        )
    )
    if not run_ids:
        return None
    maps = json.loads((out / "runs" / run_ids[0] / "maps.json").read_text())
    truth = maps["ground_truth"]
    panels = [m for m in ("unsecured", "secured") if m in maps["modes"]]
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 5.5), squeeze=False)
    colours = plt.get_cmap("tab10")
    for ax, mode in zip(axes[0], panels, strict=True):
        for robot, poses in sorted(truth.items(), key=lambda kv: int(kv[0])):
            xs, ys = [p[1] for p in poses], [p[2] for p in poses]
            ax.plot(xs, ys, "--", color=colours(int(robot) % 10), lw=0.6, alpha=0.6)
        try:
            aligned = ape(_trajectories_of(maps["modes"][mode]), _trajectories_of(truth)).aligned
        except ValueError:
            continue
        for robot, kfs in sorted(aligned.items()):
            xy = [kfs[k] for k in sorted(kfs)]
            ax.plot(
                [p[0] for p in xy],
                [p[1] for p in xy],
                "-",
                color=colours(robot % 10),
                lw=1.0,
                label=f"robot {robot}",
            )
        row = next(
            (
                r
                for r in candidates
                if r["mode"] == mode and r["byzantine"] == worst and r["attack"] == attack
            ),
            None,
        )
        rmse = f", RMSE {row['rmse']:.2f} m" if row and row.get("rmse") is not None else ""
        ax.set_title(f"{mode}, {worst} Byzantine ({attack}){rmse}")
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="upper right")
    return _save(fig, path)


def _trajectories_of(
    document: Mapping[str, Sequence[Sequence[float]]],
) -> dict[int, dict[int, Pose2]]:
    return {
        int(robot): {int(p[0]): (float(p[1]), float(p[2]), float(p[3])) for p in poses}
        for robot, poses in document.items()
    }


def _collusion(rows: Sequence[Row], path: Path) -> Path | None:
    secured = [r for r in rows if r["mode"] == "secured" and r["byzantine"] > 0]
    if not secured:
        return None
    thresholds = sorted({int(r["threshold"]) for r in secured})
    counts = _counts(secured)
    fig, ax = plt.subplots(figsize=(6, 4))
    width = 0.8 / len(counts)
    for j, c in enumerate(counts):
        values = [
            _mean(
                [
                    r["byzantine_validated"]
                    for r in secured
                    if r["byzantine"] == c and r["threshold"] == t
                ]
            )
            or 0.0
            for t in thresholds
        ]
        xs = [i + (j - (len(counts) - 1) / 2) * width for i in range(len(thresholds))]
        ax.bar(xs, values, width * 0.95, label=f"{c} Byzantine")
    ax.set_xticks(range(len(thresholds)), [str(t) for t in thresholds])
    ax.set_xlabel("security threshold")
    ax.set_ylabel("validated Byzantine loop closures")
    ax.legend()
    ax.grid(True, axis="y", alpha=0.3)
    return _save(fig, path)


def _scale(rows: Sequence[Row], path: Path) -> Path | None:
    if not rows:
        return None
    robots = sorted({int(r["robots"]) for r in rows})
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for mode in _modes(rows):
        ax1.plot(
            robots,
            [
                _mean([r["rmse"] for r in rows if r["robots"] == n and r["mode"] == mode])
                or float("nan")
                for n in robots
            ],
            "o-",
            color=MODE_COLOURS[mode],
            label=mode,
        )
    ax2.plot(
        robots, [_mean([r["sim_wall_s"] for r in rows if r["robots"] == n]) for n in robots], "o-"
    )
    ax1.set_xscale("log", base=2)
    ax2.set_xscale("log", base=2)
    ax1.set_yscale("log")
    ax1.set_xlabel("robots")
    ax2.set_xlabel("robots")
    ax1.set_ylabel("APE RMSE of honest robots (m)")
    ax2.set_ylabel("wall time of the simulation (s)")
    ax1.legend()
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    return _save(fig, path)
