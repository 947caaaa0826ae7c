"""PNG plots of an APE evaluation, drawn with matplotlib's object API on the Agg canvas.

No ``pyplot``: figures are ``matplotlib.figure.Figure`` objects rendered by
``FigureCanvasAgg``, so nothing touches a display or the global backend state.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from contracts.se2 import Pose2
from runfiles.ape import ApeResult

TABLEAU_10 = (
    "#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2",
    "#edc948", "#b07aa1", "#ff9da7", "#9c755f", "#bab0ac",
)  # fmt: skip
"""Tableau 10, the dashboard's palette (``dashboard/static/app.js``): robot ``r`` has the same
colour on the page and in the plots."""

BYZANTINE_MARK = "\u2715"  # ✕, as the dashboard marks Byzantine robots


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    FigureCanvasAgg(fig)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out


def robot_colours(robots: Collection[int]) -> dict[int, str]:
    """A distinct colour per robot id: Tableau 10 by id when every id is below 10 (as the
    dashboard), matplotlib's ``tab20`` by id below 20, else evenly spaced hues of ``turbo``."""
    ids = sorted(robots)
    if not ids or ids[-1] < len(TABLEAU_10):
        return {r: TABLEAU_10[r] for r in ids}
    from matplotlib import colormaps

    if ids[-1] < 20:
        tab20 = colormaps["tab20"]
        return {r: to_hex(tab20(r)) for r in ids}
    turbo = colormaps["turbo"]
    return {r: to_hex(turbo(0.05 + 0.9 * i / max(1, len(ids) - 1))) for i, r in enumerate(ids)}


def _xy(poses: Mapping[int, Pose2]) -> np.ndarray:
    """``(N, 2)`` positions in keyframe order."""
    return np.array([poses[k][:2] for k in sorted(poses)], dtype=float).reshape(-1, 2)


def draw_trajectories(
    ax: Axes,
    estimate: Mapping[int, Mapping[int, Pose2]],
    gt: Mapping[int, Mapping[int, Pose2]],
    byzantine: Collection[int] = (),
    colours: Mapping[int, str] | None = None,
) -> dict[int, str]:
    """Each robot in its own colour: ground truth thin and dashed, the (aligned) estimate solid
    over it in the same hue, a hollow circle at the first keyframe and a dot at the last (a
    cross for Byzantine robots), labelled ``r<id>``. Returns the colours used."""
    robots = set(gt) | set(estimate)
    colours = dict(colours) if colours is not None else robot_colours(robots)
    for robot in sorted(gt):
        xy = _xy(gt[robot])
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], "--", color=colours[robot], lw=0.7, alpha=0.55, zorder=1)
    for robot in sorted(estimate):
        xy = _xy(estimate[robot])
        if not len(xy):
            continue
        colour = colours[robot]
        byz = robot in byzantine
        ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=1.5, alpha=0.95, zorder=3)
        ax.plot(*xy[0], "o", mfc="none", mec=colour, ms=6, mew=1.4, zorder=4)
        end = ("X", 10, "black") if byz else ("o", 6, "white")
        ax.plot(*xy[-1], end[0], color=colour, ms=end[1], mec=end[2], mew=0.8, zorder=5)
        label = f"r{robot}" + (f" {BYZANTINE_MARK}" if byz else "")
        ax.annotate(
            label,
            xy[-1],
            xytext=(5, 4),
            textcoords="offset points",
            fontsize=8,
            fontweight="bold" if byz else "normal",
            color=colour,
            zorder=6,
        )
    return colours


def draw_rmse_bars(
    ax: Axes,
    result: ApeResult,
    robots: Collection[int],
    colours: Mapping[int, str],
    byzantine: Collection[int] = (),
) -> None:
    """Horizontal bars of each robot's APE RMSE (m) in its colour (hatched when Byzantine), the
    joint RMSE as a dashed line; robots without matched keyframes say ``not in map``. The bars'
    labels are the plot's colour key."""
    ids = sorted(robots)
    y = np.arange(len(ids))
    values = [result.per_robot[r].rmse if r in result.per_robot else 0.0 for r in ids]
    bars = ax.barh(y, values, height=0.6, color=[colours[r] for r in ids], edgecolor="0.2", lw=0.6)
    for bar, robot in zip(bars, ids, strict=True):
        if robot in byzantine:
            bar.set_hatch("///")
    top = max([*values, result.stats.rmse, 1e-9])
    for yi, robot, value in zip(y.tolist(), ids, values, strict=True):
        text = f"{value:.2f}" if robot in result.per_robot else "not in map"
        ax.text(value + 0.02 * top, yi, text, va="center", fontsize=7, color="0.25")
    ax.axvline(result.stats.rmse, color="0.3", ls="--", lw=1.0)
    ax.set_yticks(
        y, [f"r{r}" + (f" {BYZANTINE_MARK}" if r in byzantine else "") for r in ids], fontsize=8
    )
    for tick, robot in zip(ax.get_yticklabels(), ids, strict=True):
        tick.set_color(colours[robot])
        if robot in byzantine:
            tick.set_fontweight("bold")
    ax.invert_yaxis()
    ax.set_xlim(0, top * 1.35)
    ax.set_xlabel("APE RMSE (m)")
    ax.set_title(f"per robot (dashed: joint, {result.stats.rmse:.2f} m)", fontsize=9)
    ax.grid(True, axis="x", alpha=0.3)


def plot_trajectories_ape(
    path: str | Path,
    result: ApeResult,
    gt: Mapping[int, Mapping[int, Pose2]],
    title: str = "APE (translation, m)",
    dpi: int = 120,
    byzantine: Collection[int] = (),
) -> Path:
    """The map against ground truth, one colour per robot, with each robot's APE; saves a PNG.

    Left: the aligned estimate ``result.aligned`` (solid) over the ground truth ``gt`` (dashed,
    same hue), ``draw_trajectories``; ``byzantine`` robots end in a cross. Right: per-robot
    APE RMSE bars and the joint RMSE (``draw_rmse_bars``), which double as the colour key.
    """
    robots = set(gt) | set(result.aligned)
    fig = Figure(figsize=(11.0, 6.6))
    grid = fig.add_gridspec(1, 2, width_ratios=(3.2, 1.0))
    ax = fig.add_subplot(grid[0, 0])
    colours = draw_trajectories(ax, result.aligned, gt, byzantine)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(True, alpha=0.25)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{title}: APE RMSE {result.stats.rmse:.3f} m over {result.matched} keyframes")
    style = [
        Line2D([], [], color="0.2", lw=1.5, label="estimate (aligned)"),
        Line2D([], [], color="0.2", lw=0.7, ls="--", label="ground truth"),
        Line2D([], [], color="0.2", ls="", marker="o", mfc="none", label="first keyframe"),
        Line2D([], [], color="0.2", ls="", marker="o", mec="white", label="last keyframe"),
    ]
    if byzantine:
        style.append(
            Line2D([], [], color="0.2", ls="", marker="X", ms=8, mec="black", label="Byzantine")
        )
    ax.add_artist(ax.legend(handles=style, fontsize=7, loc="upper left", framealpha=0.85))
    if len(robots) <= 20:  # more would crowd the figure: the bars' coloured labels are the key
        keys = [
            Line2D(
                [],
                [],
                color=colours[r],
                lw=2.5,
                label=f"r{r}"
                + (f" {BYZANTINE_MARK} Byzantine" if r in byzantine else "")
                + ("" if r in result.aligned else " (not in map)"),
            )
            for r in sorted(robots)
        ]
        ax.legend(
            handles=keys,
            fontsize=7,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.09),
            ncol=min(len(keys), 5),
            frameon=False,
        )
    draw_rmse_bars(fig.add_subplot(grid[0, 1]), result, robots, colours, byzantine)
    fig.tight_layout()
    return _save(fig, path, dpi)


def plot_ape_boxplot(
    path: str | Path, result: ApeResult, title: str = "APE per robot", dpi: int = 120
) -> Path:
    """Box plot of the translation APE (m) of each robot, plus all robots jointly; saves a PNG."""
    fig = Figure(figsize=(7.0, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    robots = sorted(result.errors)
    data = [list(result.errors[r].values()) for r in robots]
    data.append([e for d in data for e in d])
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(data) + 1), [f"r{r}" for r in robots] + ["all"])
    ax.set_ylabel("APE (m)")
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path, dpi)
