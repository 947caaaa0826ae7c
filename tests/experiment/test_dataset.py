"""Real pose-graph datasets as experiment input: reading, splitting, attacking, replaying."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bftslam.experiment.dataset import (
    DatasetError,
    load_dataset,
    run_dataset,
    split,
)
from bftslam.experiment.suite import SuiteError, load_suite
from contracts.se2 import Pose2, se2_between, se2_compose

POSES = 60


def truth() -> list[Pose2]:
    """A lap around a 10 m x 5 m block, three times (loop closures between laps)."""
    out = []
    for k in range(POSES):
        a = 2 * math.pi * (k % 20) / 20
        out.append((5 * math.cos(a), 2.5 * math.sin(a), a + math.pi / 2))
    return out


def write_g2o(path: Path, toro: bool = False, noise: float = 0.0, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    gt = truth()
    lines = []
    for k, (x, y, t) in enumerate(gt):
        lines.append(f"{'VERTEX2' if toro else 'VERTEX_SE2'} {k} {x} {y} {t}")
    pairs = [(k, k + 1) for k in range(POSES - 1)]
    pairs += [(k, k + 20) for k in range(POSES - 20)]  # the same place one lap later
    pairs += [(k, k + 40) for k in range(0, POSES - 40, 2)]  # and two laps later
    for i, j in pairs:
        z = np.asarray(se2_between(gt[i], gt[j])) + rng.normal(0, noise, 3)
        if toro:  # I11 I12 I22 I33 I13 I23
            info = "400 0 400 10000 0 0"
            lines.append(
                f"EDGE2 {j} {i} " + " ".join(map(str, se2_between(gt[j], gt[i]))) + f" {info}"
            )
        else:  # I11 I12 I13 I22 I23 I33
            lines.append(f"EDGE_SE2 {i} {j} {z[0]} {z[1]} {z[2]} 400 0 0 400 0 10000")
    path.write_text("\n".join(lines) + "\n")


def write_truth(path: Path) -> None:
    path.write_text("\n".join(f"{x} {y} {t}" for x, y, t in truth()) + "\n")


@pytest.mark.parametrize("toro", [False, True])
def test_a_g2o_or_toro_graph_splits_by_time_into_robots(tmp_path: Path, toro: bool) -> None:
    write_g2o(tmp_path / "g.g2o", toro=toro)
    write_truth(tmp_path / "gt.txt")
    dataset = load_dataset(tmp_path / "g.g2o", tmp_path / "gt.txt")
    laps = POSES - 20 + (POSES - 40) // 2
    assert dataset.size == POSES and len(dataset.edges) == POSES - 1 + laps
    parts = split(dataset, 3)  # poses 0-19, 20-39, 40-59: every lap closure is inter-robot
    assert [parts.graph.num_keyframes(r) for r in range(3)] == [20, 20, 20]
    assert len(parts.inter) == laps and parts.intra == []
    senders = set()
    for edge in parts.inter:  # oriented from its sender, either robot of the pair
        (rs, ks), (rr, kr) = parts.vertex[edge.i], parts.vertex[edge.j]
        senders.add((rs, rr))
        expected = se2_between(parts.truth[rs][ks], parts.truth[rr][kr])
        assert edge.z == pytest.approx(expected, abs=1e-9)
        assert edge.covariance[0] == pytest.approx(1 / 400) and edge.covariance[8] == pytest.approx(
            1e-4
        )
    assert {(0, 1), (1, 0), (1, 2), (2, 1)} <= senders  # both directions between neighbours
    for r in range(3):  # each robot's odometry from its own start reproduces the truth
        for k, pose in parts.graph.dead_reckoning(r).items():
            world = se2_compose(parts.start[r], pose)
            assert world[:2] == pytest.approx(parts.truth[r][k][:2], abs=1e-9)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("EDGE_SE2 0 1 1 0\n", ":1: expected 11 numbers"),
        ("EDGE_SE2 0 1 a 0 0 1 0 0 1 0 1\n", ":1: not a number"),
        ("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 -1\n", ":1: information matrix is not positive definite"),
        ("VERTEX_SE2 0 0 0 0\n", "no EDGE_SE2 / EDGE2 lines"),
    ],
)
def test_a_broken_graph_gives_one_line_naming_the_file_and_line(
    tmp_path: Path, text: str, fragment: str
) -> None:
    (tmp_path / "bad.g2o").write_text(text)
    write_truth(tmp_path / "gt.txt")
    with pytest.raises(DatasetError) as err:
        load_dataset(tmp_path / "bad.g2o", tmp_path / "gt.txt")
    assert fragment in str(err.value) and "bad.g2o" in str(err.value)
    assert "\n" not in str(err.value)


def suite_file(tmp_path: Path, attacks: str = '["constant:9"]', extra: str = "") -> Path:
    write_g2o(tmp_path / "g.g2o", noise=0.005, seed=1)
    write_truth(tmp_path / "gt.txt")
    path = tmp_path / "ds.toml"
    path.write_text(
        'name = "ds"\nseeds = 1\n[[study]]\nname = "ds"\ndataset = "g.g2o"\n'
        f'ground_truth = "gt.txt"\nrobots = [3]\nbyzantine = [0, 1]\nattacks = {attacks}\n{extra}'
    )
    return path


def test_a_replay_scores_every_mode_and_the_robust_maps_survive_a_byzantine(
    tmp_path: Path,
) -> None:
    runs = load_suite(suite_file(tmp_path)).runs()
    assert [(r.byzantine, r.attack) for r in runs] == [(0, "none"), (1, "constant:9")]
    honest, attacked = (run_dataset(r) for r in runs)
    modes = {"deadreckoning", "unsecured", "gnc", "contract-only", "secured"}
    assert set(attacked.summaries) == modes
    # cycles through the committed odometry validate closures that share no keyframe
    figures = honest.summaries["secured"].dataset
    assert figures is not None and figures["honest_validated_share"] > 0.5
    assert figures["odometry_commitments_refused"] == {}
    clean = honest.summaries["unsecured"].ape_honest.rmse
    assert clean is not None and clean < 0.05
    a = {m: s.ape_honest.rmse for m, s in attacked.summaries.items()}
    assert a["unsecured"] > 10 * clean  # robot 2's +9 m closures drag the honest robots
    assert a["gnc"] < 2 * clean + 0.02 and a["secured"] < 2 * clean + 0.02
    lcs = attacked.summaries["secured"].loop_closures
    assert lcs.proposed == POSES - 20 + (POSES - 40) // 2 and lcs.byzantine_proposed > 0
    assert lcs.byzantine_validated == lcs.byzantine_validated_harmful == 0
    assert attacked.summaries["secured"].coverage.honest_keyframes_in_map == 1.0


@pytest.mark.parametrize(
    ("attacks", "extra", "fragment"),
    [
        ('["spam"]', "", "measurement attacks"),
        ('["constant:9"]', "duration_s = 10.0\n", "does not apply to a dataset replay"),
    ],
)
def test_a_dataset_study_refuses_what_has_no_meaning_for_it(
    tmp_path: Path, attacks: str, extra: str, fragment: str
) -> None:
    with pytest.raises(SuiteError, match=fragment):
        load_suite(suite_file(tmp_path, attacks, extra))


def test_city10000_ships_with_gtsam_and_splits_into_8_robots() -> None:
    dataset = load_dataset("city10000")
    assert dataset.size == 10_000 and len(dataset.edges) == 9_999 + 10_688
    parts = split(dataset, 8)
    # the 7 odometry edges that join two robots' blocks are dropped
    assert len(parts.inter) == 9_224 and len(parts.inter) + len(parts.intra) == 10_688
    # the shipped ground truth matches the measurements (noise ~0.02 m)
    residuals = [
        np.subtract(
            e.z,
            se2_between(
                parts.truth[parts.vertex[e.i][0]][parts.vertex[e.i][1]],
                parts.truth[parts.vertex[e.j][0]][parts.vertex[e.j][1]],
            ),
        )[:2]
        for e in parts.inter[::97]
    ]
    assert float(np.max(np.abs(residuals))) < 0.12
