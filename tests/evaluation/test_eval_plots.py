"""Plots render PNG files headlessly; the trajectory plot gives every robot its own colour,
draws the estimate over the ground truth in that colour, marks Byzantine robots and shows the
per-robot APE."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.image import imread

from bftslam.bench_pgo import make_synthetic_swarm
from bftslam.evaluation.plots import (
    TABLEAU_10,
    draw_rmse_bars,
    draw_trajectories,
    plot_ape_boxplot,
    plot_trajectories_ape,
    robot_colours,
)
from node.mapping.pgo import optimise
from runfiles.ape import ape

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def evaluated():
    """A 4-robot synthetic map whose robot 3 is left out of the estimate (not in the map)."""
    swarm = make_synthetic_swarm(robots=4, keyframes=40, loop_closures=8, seed=0)
    estimate = optimise(swarm.graph, swarm.loop_closures, anchor_robot=0)
    in_map = {r: p for r, p in estimate.poses.items() if r != 3}
    return ape(in_map, swarm.ground_truth), swarm.ground_truth


def test_plots_write_png_files(tmp_path: Path, evaluated) -> None:
    result, gt = evaluated
    traj = plot_trajectories_ape(tmp_path / "out" / "traj.png", result, gt, byzantine={2})
    box = plot_ape_boxplot(tmp_path / "box.png", result)
    for path in (traj, box):
        assert path.read_bytes()[:8] == PNG_MAGIC
        assert path.stat().st_size > 5000


def test_every_robot_has_its_own_colour_on_the_image(tmp_path: Path, evaluated) -> None:
    """Each robot's colour is really drawn (the estimate's lines, the bars), none is shared."""
    result, gt = evaluated
    image = imread(plot_trajectories_ape(tmp_path / "t.png", result, gt, byzantine={2}))[..., :3]
    drawn = {}
    for robot in range(4):
        distance = np.abs(image - np.array(to_rgb(TABLEAU_10[robot]))).max(axis=-1)
        drawn[robot] = int((distance < 0.02).sum())
    assert min(drawn[r] for r in (0, 1, 2)) > 1000, drawn  # trajectories and bars
    assert drawn[3] > 20, drawn  # not in the map: its key in the legend still shows it


def test_estimate_over_ground_truth_in_the_robots_hue(evaluated) -> None:
    result, gt = evaluated
    fig = Figure()
    ax = fig.add_subplot()
    colours = draw_trajectories(ax, result.aligned, gt, byzantine={2})
    assert len(set(colours.values())) == 4
    dashed = [line for line in ax.lines if line.get_linestyle() == "--"]
    solid = [line for line in ax.lines if line.get_linestyle() == "-"]
    assert sorted(line.get_color() for line in dashed) == sorted(colours[r] for r in gt)
    assert sorted(line.get_color() for line in solid) == sorted(colours[r] for r in (0, 1, 2))
    assert min(s.get_zorder() for s in solid) > max(d.get_zorder() for d in dashed)
    assert max(d.get_linewidth() for d in dashed) < min(s.get_linewidth() for s in solid)
    markers = {(line.get_color(), line.get_marker()) for line in ax.lines}
    ends = {(c, m) for c, m in markers if m not in ("o", "None")}
    assert ends == {(colours[2], "X")}  # only the Byzantine robot's last keyframe is a cross
    labels = {t.get_text() for t in ax.texts}
    assert labels == {"r0", "r1", "r2 \u2715"}


def test_rmse_bars_per_robot(evaluated) -> None:
    result, gt = evaluated
    fig = Figure()
    ax = fig.add_subplot()
    colours = robot_colours(gt)
    draw_rmse_bars(ax, result, gt, colours, byzantine={2})
    bars = ax.patches
    assert len(bars) == 4
    widths = [bar.get_width() for bar in bars]
    assert widths[:3] == pytest.approx([result.per_robot[r].rmse for r in (0, 1, 2)])
    assert widths[3] == 0.0 and any(t.get_text() == "not in map" for t in ax.texts)
    assert [bar.get_hatch() for bar in bars] == [None, None, "///", None]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["r0", "r1", "r2 \u2715", "r3"]


@pytest.mark.parametrize("n", [3, 8, 16, 64])
def test_robot_colours_are_distinct(n: int) -> None:
    colours = robot_colours(range(n))
    assert len(colours) == n and len(set(colours.values())) == n
    if n <= 10:  # as on the dashboard page
        assert colours == {r: TABLEAU_10[r] for r in range(n)}
