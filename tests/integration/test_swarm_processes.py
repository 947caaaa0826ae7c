"""The real thing: `bftslam swarm` as separate processes over Zenoh on loopback.

One router, one recorder, eight node processes and the simulator, all real processes with
explicit endpoints and multicast scouting off; SQLite ledgers on disk; an MCAP recording.
"""

import json
import subprocess
import sys
from collections import Counter

import pytest

from node.genesis import load_genesis
from node.store import BlockStore
from runfiles.recording import read_run

pytestmark = pytest.mark.integration

# Everyone in radio range (the filter still runs) so that a short run closes triangles.
SCENARIO = """
name = "dense-test"
comm_range = 100.0
"""


def run_swarm(tmp_path, mode):
    scenario = tmp_path / "dense.toml"
    scenario.write_text(SCENARIO)
    out = tmp_path / mode
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bftslam",
            "swarm",
            "--duration",
            "600",
            "--speed",
            "30",
            "--byzantine",
            "2",
            "--attack",
            "constant:9",
            "--mode",
            mode,
            "--seed",
            "3",
            "--scenario",
            str(scenario),
            "--out",
            str(out),
            "--no-dashboard",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out, json.loads(proc.stdout)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("swarm")
    return {mode: run_swarm(tmp, mode) for mode in ("secured", "unsecured")}


def test_chains_converge_with_equal_state_roots(runs):
    out, summary = runs["secured"]
    assert summary["chain"]["state_roots_agree"] is True
    assert summary["chain"]["height"] > 20
    genesis = load_genesis(out / "genesis.json")
    heads = set()
    for robot in range(8):
        with BlockStore(out / f"node{robot}" / "ledger.sqlite", genesis) as store:
            verdict = store.verify()
            assert verdict.fault is None
            heads.add((verdict.ledger.head.hash, verdict.ledger.state.state_root()))
    assert len(heads) == 1


def test_byzantine_proposals_are_never_validated(runs):
    _, summary = runs["secured"]
    lc = summary["loop_closures"]
    assert lc["byzantine_proposed"] > 0
    assert lc["validated"] > 0
    assert lc["byzantine_validated"] == 0
    assert summary["reputation"]["6"] == summary["reputation"]["7"] == 0


def test_secured_map_beats_unsecured_with_byzantines(runs):
    """An RMSE counts only next to its coverage (issue 13): an unsecured node whose map stops
    converging under Byzantine closures publishes no new map, so it is left with a small early
    map whose RMSE is low (seen: 0.034 m over 14 % of the honest keyframes, against secured's
    0.089 m over 83 %). Secured must cover at least as much, and be twice as accurate or cover
    twice as much."""
    secured, unsecured = runs["secured"][1], runs["unsecured"][1]
    s_cov = secured["coverage"]["honest_keyframes_in_map"]
    u_cov = unsecured["coverage"]["honest_keyframes_in_map"]
    assert s_cov >= u_cov
    s_rmse, u_rmse = secured["ape_honest"]["rmse"], unsecured["ape_honest"]["rmse"]
    assert s_rmse < u_rmse / 2 or s_cov >= 2 * u_cov


def test_recording_round_trips(runs):
    out, _ = runs["secured"]
    kinds = Counter()
    undecodable = 0
    for topic, _log_ns, record in read_run(out / "run.mcap"):
        kinds[topic.rsplit("/", 1)[-1]] += 1
        undecodable += "undecodable" in record
        if topic.endswith("/block"):
            assert len(record["hash"]) == 64 and record["height"] >= 1
    assert undecodable == 0
    for topic in (
        "clock",
        "proximity",
        "groundtruth",
        "run",
        "control",
        "sensor",
        "tx",
        "block",
        "head",
        "posegraph",
        "estimate",
        "status",
    ):
        assert kinds[topic] > 0, topic
    log = (out / "logs" / "recorder.log").read_text()
    assert f"recorded {sum(kinds.values())} messages" in log
