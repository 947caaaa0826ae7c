"""PNG plots of an APE evaluation, drawn with matplotlib's object API on the Agg canvas.

No ``pyplot``: figures are ``matplotlib.figure.Figure`` objects rendered by
``FigureCanvasAgg``, so nothing touches a display or the global backend state.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from bftslam.evaluation.ape import ApeResult
from contracts.se2 import Pose2


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    FigureCanvasAgg(fig)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out


def plot_trajectories_ape(
    path: str | Path,
    result: ApeResult,
    gt: Mapping[int, Mapping[int, Pose2]],
    title: str = "APE (translation, m)",
    dpi: int = 120,
) -> Path:
    """Ground truth (grey, dashed) under the aligned estimate coloured by APE; saves a PNG.

    Each aligned robot trajectory is a ``LineCollection`` whose segment ``k -> k+1`` has the
    colour of the mean APE of its two keyframes, on one colour scale shared by all robots, with
    a colour bar.
    """
    fig = Figure(figsize=(7.0, 6.0))
    ax = fig.add_subplot(1, 1, 1)
    all_errors = [e for kfs in result.errors.values() for e in kfs.values()]
    vmax = max(all_errors) if all_errors else 1.0
    norm = Normalize(vmin=0.0, vmax=vmax if vmax > 0 else 1.0)
    mappable = None
    for _robot, kfs in sorted(gt.items()):
        keys = sorted(kfs)
        xy = np.array([kfs[k][:2] for k in keys])
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], "--", color="0.6", linewidth=0.8)
    for robot, kfs in sorted(result.aligned.items()):
        keys = sorted(kfs)
        xy = np.array([kfs[k][:2] for k in keys])
        if len(xy) < 2:
            continue
        err = np.array([result.errors[robot][k] for k in keys])
        segments = np.stack([xy[:-1], xy[1:]], axis=1)
        lines = LineCollection(list(segments), cmap="viridis", norm=norm, linewidths=1.6)
        lines.set_array(0.5 * (err[:-1] + err[1:]))
        mappable = ax.add_collection(lines)
        ax.annotate(f"r{robot}", xy[0], fontsize=8)
    if mappable is not None:
        fig.colorbar(mappable, ax=ax, label="APE (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{title}; RMSE {result.stats.rmse:.3f} m")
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
