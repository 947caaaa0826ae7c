"""``bftslam evaluate``: a synthetic two-robot recording written with ``RunWriter``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bftslam import cli
from bftslam.evaluation.run import RunDataError, evaluate, load_run
from contracts.se2 import Pose2, se2_between, se2_compose, se2_inverse, wrap_angle
from node import messages
from node.documents import LoopClosureRow
from runfiles.export import read_g2o, read_tum
from runfiles.recording import RunWriter, read_run

SWARM = "lab"
P = f"bftslam/{SWARM}"
KEYFRAMES = 20
IN_MAP = 18  # the node's map holds keyframes 0..17 of each robot
ALIGN: Pose2 = (3.0, -2.0, 0.7)  # the estimate frame = ALIGN^-1 * world
NOISE = 0.01
BYZ_OFFSET = 0.5
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ODO_COV = (1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4)
LC_FIELDS = LoopClosureRow._fields
LC_COV = (0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001)


def true_pose(robot: int, kf: int) -> Pose2:
    return (0.5 * kf, 2.0 * robot + math.sin(0.3 * kf), wrap_angle(0.3 * math.cos(0.3 * kf)))


def ns(t: float) -> int:
    return int(1_700_000_000e9 + t * 1e9)


def lc_entry(sender: int, skf: int, receiver: int, rkf: int, **kw: Any) -> dict[str, Any]:
    base = {
        "index": 0,
        "scene": "s1",
        "sender": sender,
        "sender_keyframe": skf,
        "receiver": receiver,
        "receiver_keyframe": rkf,
        "transform": [0.0, 2.0, 0.0],
        "status": "validated",
        "security_level": 1,
        "robot_sets": [[0, 1, 5]],
        "tx_id": "ab" * 32,
        "block_height": 3,
    }
    entry = base | kw
    entry["robot_sets"] = [{"robots": s} for s in entry["robot_sets"]]
    return entry


def status(robot: int, full: bool, counters: dict[str, int]) -> dict[str, Any]:
    body: dict[str, Any] = {
        "type": "status",
        "v": 2,
        "robot": robot,
        "t": 20.0,
        "full": full,
        "mode": "secured",
        "attack": "constant",
        "head": {"height": 7, "hash": "cd" * 32, "total_difficulty": 14},
        "state_root": "ef" * 32,
        "balances": [{"robot": 0, "balance": 302}, {"robot": 1, "balance": 290}],
        "reputation": [{"robot": 0, "reputation": 3}, {"robot": 1, "reputation": 0}],
        "neighbours": [1 - robot],
        "counters": [{"name": k, "count": v} for k, v in counters.items()],
    }
    if full:
        body["loop_closures"] = [
            lc_entry(0, 5, 1, 5, security_level=2, validated_t=9.0),
            lc_entry(0, 10, 1, 10, validated_t=13.0),
            lc_entry(1, 12, 0, 12, validated_t=15.0),  # Byzantine, validated
            lc_entry(1, 14, 0, 14, status="refused", security_level=0, robot_sets=[]),
        ]
    return body


def write_recording(path: Path, *, estimate: bool = True, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    with RunWriter(path) as w:
        w.write(
            f"{P}/run",
            {
                "type": "run",
                "v": 2,
                "swarm": SWARM,
                "robots": 2,
                "byzantine": [1],
                "attack": "constant",
                "mode": "secured",
                "duration_s": 20.0,
                "seed": 7,
                "speed": 2.0,
                "wall_start": 1_700_000_000.0,
            },
            ns(0),
        )
        for robot in (0, 1):
            prev = true_pose(robot, 0)
            origin = prev
            for kf in range(KEYFRAMES):
                t = float(kf)
                cur = true_pose(robot, kf)
                gt = messages.GroundTruth(t, robot, cur, kf)
                w.write(f"{P}/groundtruth", json.loads(messages.encode_message(gt)), ns(t))
                odo = se2_between(prev, cur) if kf else (0.0, 0.0, 0.0)
                km = messages.KeyframeMsg(
                    robot,
                    kf,
                    t,
                    se2_between(origin, cur),
                    odo,
                    ODO_COV if kf else (0.0,) * 9,  # type: ignore[arg-type]
                )
                w.write(f"{P}/robot/{robot}/sensor", json.loads(messages.encode_message(km)), ns(t))
                prev = cur
        for skf, sender, receiver in ((5, 0, 1), (10, 0, 1), (12, 1, 0), (14, 1, 0)):
            m = messages.LoopClosureMeasurement(
                t=skf + 0.5,
                scene="s1",
                sender=sender,
                sender_keyframe=skf,
                receiver=receiver,
                receiver_keyframe=skf,
                transform=se2_between(true_pose(sender, skf), true_pose(receiver, skf)),
                covariance=LC_COV,  # type: ignore[arg-type]
                sender_pose=(0.0, 0.0, 0.0),
                receiver_pose=(0.0, 0.0, 0.0),
                descriptor="d",
            )
            w.write(f"{P}/robot/{sender}/sensor", json.loads(messages.encode_message(m)), ns(m.t))
        if estimate:
            # estimate pose = ALIGN^-1 * world pose (+ noise; Byzantine robot 1 shifted)
            inv = se2_inverse(ALIGN)
            poses: list[dict[str, Any]] = []
            for robot in (0, 1):
                rows = []
                for kf in range(IN_MAP):
                    x, y, th = se2_compose(inv, true_pose(robot, kf))
                    dx, dy = rng.normal(0.0, NOISE, 2)
                    shift = BYZ_OFFSET if robot == 1 else 0.0
                    rows.append({"keyframe": kf, "x": x + dx + shift, "y": y + dy, "theta": th})
                poses.append({"robot": robot, "poses": rows})
            w.write(
                f"{P}/robot/0/estimate",
                {
                    "type": "estimate",
                    "v": 2,
                    "robot": 0,
                    "t": 19.0,
                    "mode": "secured",
                    "anchor": 0,
                    "poses": poses,
                    "included": [0, 1],
                    "excluded": [],
                    "loop_closures": [
                        dict(zip(LC_FIELDS, [0, 5, 1, 5, 0.0, 2.0, 0.0], strict=True)),
                        dict(zip(LC_FIELDS, [0, 10, 1, 10, 0.0, 2.0, 0.0], strict=True)),
                    ],
                    "final": True,
                },
                ns(19.0),
            )
        w.write(f"{P}/robot/0/status", status(0, False, {"bad_signature": 1}), ns(19.0))
        w.write(f"{P}/robot/0/status", status(0, True, {"bad_signature": 2}), ns(19.5))
        w.write(f"{P}/robot/1/status", status(1, False, {"bad_signature": 1, "range": 4}), ns(19.6))
        control = {"type": "control", "v": 1, "command": "finish", "t": 20.0, "wall_s": 10.0}
        w.write(f"{P}/control", control, ns(20.0))


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    write_recording(path)
    return path


def test_read_run_roundtrip(recording: Path) -> None:
    items = list(read_run(recording))
    assert len(items) == 1 + 2 * 2 * KEYFRAMES + 4 + 1 + 3 + 1
    times = [t for _, t, _ in items]
    assert times == sorted(times)
    assert items[0][0] == f"{P}/run" and items[0][2]["swarm"] == SWARM


def test_summary_fields(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "eval"
    assert cli.main(["evaluate", str(recording), "--out", str(out)]) == 0
    headline = capsys.readouterr().out
    assert "(secured mode, constant)" in headline and "honest APE RMSE" in headline
    assert "over 90.0% of the honest keyframes" in headline
    assert "dead reckoning would give 0.000 m" in headline
    assert "approved 3/4" in headline and "Byzantine validated 1/2" in headline
    s = json.loads((out / "summary.json").read_text())
    # exact odometry from the true start: dead reckoning over the honest robot 0 is the truth
    assert s["deadreckoning"]["rmse"] == pytest.approx(0.0, abs=1e-9)
    assert s["deadreckoning"]["keyframes"] == KEYFRAMES
    assert (s["mode"], s["robots"], s["byzantine"], s["attack"]) == ("secured", 2, [1], "constant")
    assert (s["duration_s"], s["seed"], s["node"]) == (20.0, 7, 0)
    assert set(s["ape"]) >= {"rmse", "mean", "median", "std", "min", "max"}
    assert s["ape_honest"]["rmse"] < 3 * NOISE  # rigid transform recovered by the alignment
    assert s["ape"]["rmse"] > 0.1  # the shifted Byzantine robot shows in the joint APE
    assert set(s["per_robot"]) == {"0", "1"}
    for robot in ("0", "1"):  # ONE joint alignment splits the shift between the robots
        assert s["per_robot"][robot]["rmse"] == pytest.approx(BYZ_OFFSET / 2, abs=0.05)
    assert s["coverage"] == {
        "honest_keyframes_in_map": IN_MAP / KEYFRAMES,
        "honest_keyframes": KEYFRAMES,
        "in_map": IN_MAP,
    }
    assert s["excluded_robots"] == []
    lc = s["loop_closures"]
    assert (lc["proposed"], lc["validated"], lc["refused"]) == (4, 3, 1)
    assert lc["approved_share"] == 0.75
    assert (lc["byzantine_proposed"], lc["byzantine_validated"]) == (2, 1)
    assert lc["byzantine_validated_multi"] == 0
    # latencies: 9 - 5.5, 13 - 10.5, 15 - 12.5
    assert lc["latency_s"]["median"] == pytest.approx(2.5)
    assert lc["latency_s"]["max"] == pytest.approx(3.5)
    assert lc["latency_s"]["mean"] == pytest.approx((3.5 + 2.5 + 2.5) / 3)
    assert s["security_levels"] == {"1": 2, "2": 1}
    assert s["reputation"] == {"0": 3, "1": 0} and s["balances"] == {"0": 302, "1": 290}
    chain = s["chain"]
    assert (chain["height"], chain["heads_agree"], chain["state_roots_agree"]) == (7, True, True)
    assert s["wall_s"] == 10.0 and s["realtime_factor"] == 2.0
    assert s["dropped"] == {"bad_signature": 3, "range": 4} and s["dropped_total"] == 7


def test_files_written(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "eval"
    assert cli.main(["evaluate", str(recording), "--out", str(out), "--node", "0"]) == 0
    for robot in (0, 1):
        stamps, gt = read_tum(out / "tum" / f"robot_{robot}_gt.txt")
        assert stamps == [float(k) for k in range(KEYFRAMES)]
        est_stamps, est = read_tum(out / "tum" / f"robot_{robot}_est.txt")
        assert est_stamps == [float(k) for k in range(IN_MAP)]
        # aligned into the ground-truth frame by the joint alignment: half the shift remains
        err = [math.dist(a[:2], b[:2]) for a, b in zip(est, gt, strict=False)]
        assert all(abs(e - BYZ_OFFSET / 2) < 0.1 for e in err)
    vertices, edges = read_g2o(out / "graph.g2o")
    assert len(vertices) == 2 * IN_MAP  # the estimated keyframes
    assert len(edges) == 2 * (IN_MAP - 1) + 2  # odometry + the map's loop closures
    for name in ("trajectories.png", "ape_box.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC


def test_missing_pieces_are_one_line_errors(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    no_estimate = tmp_path / "no_est.mcap"
    write_recording(no_estimate, estimate=False)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    cases = [
        ([str(no_estimate)], f"{P}/robot/0/estimate"),
        ([str(recording), "--node", "1"], f"{P}/robot/1/estimate"),
        ([str(tmp_path / "missing.mcap")], "no such file"),
        ([str(junk)], "not an MCAP file"),
    ]
    for argv, text in cases:
        assert cli.main(["evaluate", *argv, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("bftslam: error:") and text in err and "\n" not in err
    empty = tmp_path / "empty.mcap"
    with RunWriter(empty):
        pass
    with pytest.raises(RunDataError, match=f"{P.split('/')[0]}/<swarm>/run"):
        evaluate(load_run(empty))
