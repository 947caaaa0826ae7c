"""Plots render PNG files headlessly."""

from __future__ import annotations

from pathlib import Path

from bftslam.bench_pgo import make_synthetic_swarm
from bftslam.evaluation.ape import ape
from bftslam.evaluation.plots import plot_ape_boxplot, plot_trajectories_ape
from node.mapping.pgo import optimise

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_plots_write_png_files(tmp_path: Path) -> None:
    swarm = make_synthetic_swarm(robots=3, keyframes=40, loop_closures=6, seed=0)
    estimate = optimise(swarm.graph, swarm.loop_closures, anchor_robot=0)
    result = ape(estimate.poses, swarm.ground_truth)
    traj = plot_trajectories_ape(tmp_path / "out" / "traj.png", result, swarm.ground_truth)
    box = plot_ape_boxplot(tmp_path / "box.png", result)
    for path in (traj, box):
        assert path.read_bytes()[:8] == PNG_MAGIC
        assert path.stat().st_size > 5000
