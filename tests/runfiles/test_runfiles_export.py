"""TUM, g2o, JSON and CSV files parse back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gtsam
import numpy as np
import pytest

from bftslam.bench_pgo import make_synthetic_swarm
from node.mapping.pgo import optimise
from node.mapping.pose_graph import LoopClosureEdge
from runfiles.ape import ape
from runfiles.export import (
    ape_table_rows,
    g2o_vertex_id,
    read_csv,
    read_g2o,
    read_tum,
    write_csv,
    write_g2o,
    write_json,
    write_tum,
    write_tum_trajectories,
)


def test_tum_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    poses = [
        (float(x), float(y), float(t))
        for x, y, t in zip(
            rng.uniform(-9, 9, 30), rng.uniform(-9, 9, 30), rng.uniform(-3, 3, 30), strict=True
        )
    ]
    poses.append((1.0, 2.0, math.pi))
    stamps = [0.5 * i for i in range(len(poses))]
    write_tum(tmp_path / "t.tum", stamps, poses)
    line = (tmp_path / "t.tum").read_text().splitlines()[0].split()
    assert len(line) == 8 and float(line[3]) == 0.0
    read_stamps, read_poses = read_tum(tmp_path / "t.tum")
    assert read_stamps == pytest.approx(stamps)
    for got, want in zip(read_poses, poses, strict=True):
        assert got[:2] == pytest.approx(want[:2], abs=1e-8)
        assert math.remainder(got[2] - want[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-8)
    with pytest.raises(ValueError):
        write_tum(tmp_path / "bad.tum", [0.0], [])
    files = write_tum_trajectories(tmp_path / "trajs", {3: {0: poses[0], 1: poses[1]}})
    assert [f.name for f in files] == ["robot_3.tum"]
    assert read_tum(files[0])[0] == [0.0, 1.0]


def test_g2o_round_trip_and_gtsam_reads_it(tmp_path: Path) -> None:
    swarm = make_synthetic_swarm(robots=2, keyframes=20, loop_closures=3, seed=2)
    edges = [*swarm.loop_closures, LoopClosureEdge(0, 1, 1, 2, (0.1, 0.2, 0.3))]
    estimate = optimise(swarm.graph, edges, anchor_robot=0)
    path = tmp_path / "graph.g2o"
    write_g2o(path, swarm.graph, edges, estimate)
    vertices, g2o_edges = read_g2o(path)
    assert len(vertices) == 40
    assert len(g2o_edges) == 2 * 19 + len(edges)
    assert vertices[g2o_vertex_id(1, 7)] == pytest.approx(estimate.poses[1][7], abs=1e-8)
    odo = swarm.graph.odometry_edges(0)[4]
    i, j, t, info = g2o_edges[4]
    assert (i, j) == (g2o_vertex_id(0, 4), g2o_vertex_id(0, 5))
    assert t == pytest.approx(odo.odometry, abs=1e-8)
    assert info == pytest.approx(
        (1.0 / odo.covariance[0], 0.0, 0.0, 1.0 / odo.covariance[4], 0.0, 1.0 / odo.covariance[8]),
        rel=1e-6,
    )
    graph, initial = gtsam.readG2o(str(path), False)
    assert graph.size() == len(g2o_edges)
    assert initial.size() == 40
    pose = initial.atPose2(g2o_vertex_id(1, 7))
    assert (pose.x(), pose.y()) == pytest.approx(estimate.poses[1][7][:2], abs=1e-8)
    write_g2o(tmp_path / "dr.g2o", swarm.graph, [])
    dr_vertices, _ = read_g2o(tmp_path / "dr.g2o")
    assert dr_vertices[g2o_vertex_id(1, 5)] == pytest.approx(
        swarm.graph.dead_reckoning(1)[5], abs=1e-8
    )


def test_json_and_csv_tables_round_trip(tmp_path: Path) -> None:
    swarm = make_synthetic_swarm(robots=2, keyframes=20, loop_closures=3, seed=2)
    result = ape({0: swarm.graph.dead_reckoning(0)}, swarm.ground_truth)
    write_json(
        tmp_path / "ape.json",
        {"stats": result.stats, "rotation": result.rotation, "nan": float("nan")},
    )
    data = json.loads((tmp_path / "ape.json").read_text())
    assert data["stats"]["count"] == 20
    assert data["nan"] is None
    assert len(data["rotation"]) == 2
    rows = ape_table_rows(result, label="dr")
    write_csv(tmp_path / "ape.csv", [*rows, {"label": "extra", "note": "x"}])
    back = read_csv(tmp_path / "ape.csv")
    assert back[0]["robot"] == "0" and back[1]["robot"] == "all"
    assert float(back[1]["rmse"]) == pytest.approx(result.stats.rmse)
    assert back[2]["note"] == "x" and back[0]["note"] == ""
