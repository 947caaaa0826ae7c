"""``bftslam contract replay``: output format, flags and one-line errors."""

import json

import pytest

from bftslam.cli import main
from bftslam.workloads import random_meetings
from tests.contracts.builders import measure, scene_poses


def write_lines(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return str(path)


def thesis_example(tmp_path):
    import numpy as np

    poses = scene_poses(np.random.default_rng(1), [1, 2, 3, 4])
    rng = np.random.default_rng(2)
    rows = [
        measure(rng, "s3", s, r, poses, covariance=False).to_dict()
        for s, r in [(1, 2), (2, 3), (3, 1), (2, 4), (4, 1)]
    ]
    return write_lines(tmp_path / "p.jsonl", rows)


def test_replay_prints_the_documented_json(tmp_path, capsys):
    assert main(["contract", "replay", thesis_example(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [lc["security_level"] for lc in out["loop_closures"]] == [2, 1, 1, 1, 1]
    assert {lc["status"] for lc in out["loop_closures"]} == {"validated"}
    assert out["loop_closures"][0] == {
        "index": 0,
        "status": "validated",
        "security_level": 2,
        "reason": None,
    }
    assert out["triangles"] == [[0, 1, 2], [0, 3, 4]]
    assert out["reputation"] == {"1": 2, "2": 2, "3": 1, "4": 1}
    assert out["balances"] == {"1": 101, "2": 102, "3": 101, "4": 101}


def test_replay_flags_change_the_rules(tmp_path, capsys):
    path = thesis_example(tmp_path)
    assert (
        main(
            [
                "contract",
                "replay",
                path,
                "--security-threshold",
                "2",
                "--stake",
                "3",
                "--reward",
                "0",
                "--initial-balance",
                "10",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert [lc["status"] for lc in out["loop_closures"]] == ["validated"] + ["pending"] * 4
    # 1->2 validated returns its stake; robot 2 has two pending stakes of 3.
    assert out["balances"] == {"1": 10, "2": 4, "3": 7, "4": 7}
    assert main(["contract", "replay", path, "--translation-tolerance", "1e-9"]) == 0
    assert json.loads(capsys.readouterr().out)["triangles"] == []


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("{not json", "line 2: invalid JSON"),
        ('{"scene": "s"}', "line 2: missing field(s)"),
        (
            '{"scene": "s", "sender": 1, "sender_keyframe": 1, "receiver": 2, '
            '"receiver_keyframe": 1, "transform": [1, "x", 0]}',
            "line 2: transform must be",
        ),
        ("[1, 2]", "line 2: a proposal must be a JSON object"),
    ],
)
def test_malformed_line_is_a_one_line_error(tmp_path, capsys, line, message):
    good = random_meetings(1, 3, 1)[0].to_dict()
    path = tmp_path / "bad.jsonl"
    path.write_text(json.dumps(good) + "\n" + line + "\n")
    assert main(["contract", "replay", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_missing_file_and_bad_flag(tmp_path, capsys):
    assert main(["contract", "replay", str(tmp_path / "nope.jsonl")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["contract", "replay", thesis_example(tmp_path), "--security-threshold", "0"]) == 2
    assert "security_threshold" in capsys.readouterr().err
