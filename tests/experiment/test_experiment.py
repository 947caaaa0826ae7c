"""``bftslam experiment``: suites, seeded reproducibility, modes sharing one simulation, outputs."""

import csv
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from bftslam.experiment import runner
from bftslam.experiment.results import COLUMNS
from bftslam.experiment.runner import run_suite, write_run
from bftslam.experiment.single import run_config, run_one
from bftslam.experiment.suite import RunSpec, SuiteError, load_suite, suite_names
from bftslam.inprocess import run_in_process
from node.documents import Estimate
from simulator.scenario import default_scenario

# Everyone in radio range: loop closures are validated within a few simulated minutes.
DENSE = default_scenario().with_overrides(comm_range=100.0)
MODES = ("deadreckoning", "unsecured", "gnc", "contract-only", "secured")


def spec(seed=1, byzantine=2, attack="constant:9", duration=300.0, **changes):
    return RunSpec(
        suite="test",
        study="byzantine",
        scenario=DENSE,
        robots=8,
        byzantine=byzantine,
        attack=attack,
        seed=seed,
        modes=MODES,
        duration_s=duration,
        **changes,
    )


@pytest.fixture(scope="module")
def outcome():
    return run_one(spec(duration=600.0))


def summary_bytes(result, tmp: Path) -> bytes:
    return (write_run(result, tmp) / "summary.json").read_bytes()


def test_a_seeded_run_reproduces_its_summary_bit_for_bit(tmp_path):
    first, again, other = run_one(spec()), run_one(spec()), run_one(spec(seed=2))
    assert summary_bytes(again, tmp_path / "a") == summary_bytes(first, tmp_path / "b")
    assert summary_bytes(other, tmp_path / "c") != summary_bytes(first, tmp_path / "b")


def test_modes_scored_at_the_end_equal_a_node_started_in_that_mode():
    # The claim that lets modes share one simulation: a node run in `unsecured` mode publishes
    # exactly the map the observer computes for `unsecured` at the end of a shared (secured) run.
    honest = spec(byzantine=0, attack="none", duration=600.0)
    s = run_config(honest)
    assert s.mode == "secured"
    overrides = dict(s.node_overrides, pgo_on_finish=True)
    direct = run_in_process(replace(s, mode="unsecured", node_overrides=overrides))
    published = direct.nodes[0].latest_estimate_json
    shared = run_one(honest).maps["unsecured"]
    assert published is not None and published["mode"] == "unsecured"
    estimate = Estimate.from_json(published)
    assert {str(r): [list(row) for row in rows] for r, rows in estimate.poses.items()} == shared


def test_the_summary_scores_every_mode_and_secured_keeps_byzantines_out(outcome):
    assert set(outcome.summaries) == set(MODES)
    secured = outcome.summaries["secured"]
    unsecured = outcome.summaries["unsecured"]
    lcs = secured.loop_closures
    assert lcs.validated > 0
    assert lcs.byzantine_validated == 0
    assert secured.reputation[6] == secured.reputation[7] == 0
    assert unsecured.ape_honest.rmse > 3 * secured.ape_honest.rmse
    assert outcome.summaries["deadreckoning"].coverage.honest_keyframes_in_map == 1.0
    document = secured.deterministic_json()
    assert "wall_s" not in document and "realtime_factor" not in document
    assert document["loop_closures"]["byzantine_validated_harmful"] == 0


def test_initial_loop_closures_join_every_honest_robot_to_robot_0():
    with_lc = run_one(spec(duration=60.0, initial_loop_closures=True))
    without = run_one(spec(duration=60.0))
    joined = with_lc.summaries["secured"]
    assert joined.excluded_robots == (6, 7)
    assert len(without.summaries["secured"].excluded_robots) > 2


def test_shipped_suites_load_and_expand():
    assert {"thesis", "collusion", "scale"} <= set(suite_names())
    thesis = load_suite("thesis")
    runs = thesis.runs()
    byzantine = [r for r in runs if r.study == "byzantine"]
    assert len(byzantine) == 5 * (1 + 5 * 4)  # 0 Byzantines once, 1..5 with 4 attacks
    assert {r.attack for r in byzantine if r.byzantine == 0} == {"none"}
    assert all(set(r.modes) == set(MODES) for r in byzantine)
    levels = [r for r in runs if r.study == "security_levels"]
    assert len(levels) == 5 and all(r.scenario.comm_range == 5.0 for r in levels)
    assert len({r.run_id for r in runs}) == len(runs)
    scale = load_suite("scale").runs()
    assert [r.robots for r in scale] == [8, 16, 32, 64]
    assert [r.byzantine for r in scale] == [2, 4, 8, 16]
    assert all(r.scenario.n_robots == r.robots for r in scale)


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('name = "x"\n', "needs at least one [[study]]"),
        ('name = "x"\nbogus = 1\n[[study]]\nname = "a"\n', "unknown key 'bogus'"),
        ('[[study]]\nname = "a"\nmodes = ["fast"]\n', "key 'modes'"),
        ('[[study]]\nname = "a"\nattacks = ["laser:3"]\n', "key 'attacks'"),
        ('[[study]]\nname = "a"\nbyzantine = [8]\n', "below the robot count"),
        ('[[study]]\nname = "a"\nscenario_overrides = { comm_range = -1.0 }\n', "comm_range"),
        ("[[study\n", "invalid TOML"),
    ],
)
def test_a_broken_suite_file_gives_one_line_naming_the_file(tmp_path, body, message):
    path = tmp_path / "broken.toml"
    path.write_text(body)
    with pytest.raises(SuiteError) as err:
        load_suite(path)
    text = str(err.value)
    assert str(path) in text and message in text and "\n" not in text


def tiny_suite(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(
        'name = "tiny"\nseeds = 2\n[[study]]\nname = "byzantine"\nduration_s = 120.0\n'
        'byzantine = [1]\nattacks = ["random:9"]\nmodes = ["unsecured", "secured"]\n'
        "scenario_overrides = { comm_range = 100.0 }\n"
    )
    return path


def test_a_failed_run_is_reported_with_its_seed_and_the_suite_goes_on(tmp_path, monkeypatch):
    real = runner.run_one

    def flaky(s):
        if s.seed == 2:
            raise RuntimeError("injected failure")
        return real(s)

    monkeypatch.setattr(runner, "run_one", flaky)
    result = run_suite(load_suite(tiny_suite(tmp_path)), tmp_path / "out", jobs=1)
    assert [(seed, "injected failure" in err) for _, seed, err in result.failures] == [(2, True)]
    assert [r["seed"] for r in result.rows if r["error"] is None] == [1, 1]
    assert all("injected failure" in r["error"] for r in result.rows if r["seed"] == 2)


def test_the_command_writes_results_figures_and_report(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bftslam",
            "experiment",
            str(tiny_suite(tmp_path)),
            "--jobs",
            "2",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == COLUMNS
    assert {(r["mode"], r["seed"]) for r in rows} == {
        (m, s) for m in ("unsecured", "secured") for s in ("1", "2")
    }
    assert len(json.loads((out / "results.json").read_text())) == 4
    report = (out / "report.md").read_text()
    assert "Against the thesis" in report and "0.234 m" in report
    assert (out / "figures" / "rmse_box.png").stat().st_size > 10_000
    assert (out / "runs" / "byzantine-n8-b1-random9-t1-s1" / "maps.json").is_file()


def test_an_unknown_suite_is_a_one_line_error():
    proc = subprocess.run(
        [sys.executable, "-m", "bftslam", "experiment", "nonesuch"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "shipped suites" in proc.stderr


def test_publish_replaces_only_its_own_section(tmp_path):
    from bftslam.experiment.report import publish

    figure = tmp_path / "figures" / "rmse_box.png"
    figure.parent.mkdir()
    figure.write_bytes(b"png")
    report = tmp_path / "report.md"
    doc = tmp_path / "docs" / "results.md"
    doc.parent.mkdir()
    doc.write_text("# Results\n\nHand-written notes stay.\n")
    for run in ("first", "second"):
        report.write_text(
            f"# Experiment `thesis`\n\n## Table\n\n{run}\n\n![x](figures/rmse_box.png)\n"
        )
        publish(report, [figure], doc, "thesis")
        publish(report, [figure], doc, "collusion")
    text = doc.read_text()
    assert "Hand-written notes stay." in text
    assert "first" not in text and text.count("second") == 2
    assert "](results/thesis/rmse_box.png)" in text
    assert (doc.parent / "results" / "collusion" / "rmse_box.png").read_bytes() == b"png"


def test_replaying_a_memoised_simulation_equals_stepping_a_new_one():
    s = run_config(spec(duration=200.0))
    fresh = run_in_process(s)
    replayed = run_in_process(s, reuse_simulation=True)
    again = run_in_process(s, reuse_simulation=True)
    for a, b in ((fresh, replayed), (fresh, again)):
        assert {r: n.ledger.state.state_root() for r, n in a.nodes.items()} == {
            r: n.ledger.state.state_root() for r, n in b.nodes.items()
        }
        assert {r: n.ledger.head.hash for r, n in a.nodes.items()} == {
            r: n.ledger.head.hash for r, n in b.nodes.items()
        }
        assert a.simulation.keyframe_ground_truth == b.simulation.keyframe_ground_truth


def test_secured_gnc_keeps_robots_whose_every_loop_closure_it_weighs_out():
    # Thesis scenario, 900 s, robots 6 and 7 constant-world:9: GNC weighed out every closure of
    # robot 6, which then floated, and GTSAM raised "indeterminate linear system" for the
    # secured map (the whole run failed). A vague prior per robot keeps the solve determinate.
    from simulator.scenario import load_scenario

    run = RunSpec(
        suite="test",
        study="byzantine",
        scenario=load_scenario("thesis"),
        robots=8,
        byzantine=2,
        attack="constant-world:9",
        seed=1,
        modes=("gnc", "secured"),
        duration_s=900.0,
    )
    outcome = run_one(run)
    for mode in ("gnc", "secured"):
        summary = outcome.summaries[mode]
        assert summary.estimate_converged is True
        assert summary.ape_honest.rmse is not None and summary.ape_honest.rmse < 0.3
