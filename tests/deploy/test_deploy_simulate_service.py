"""``bftslam simulate`` as a compose service: --wait-for-nodes, --run-info and --forever."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from bftslam.swarm import free_port
from node.crypto import dev_simulator_key, public_key
from node.genesis import load_genesis
from node.keys import Keys
from node.sealed import SealVerifier
from tests.zenoh_loopback import open_client

pytestmark = pytest.mark.integration


def test_waits_for_nodes_publishes_run_info_and_runs_past_its_duration(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = Keys("svc")
    info = tmp_path / "run.json"
    info.write_text(json.dumps({"byzantine": [6, 7], "attack": "constant:9", "mode": "secured"}))
    genesis, sim_key = dev_genesis(tmp_path)
    router = subprocess.Popen([sys.executable, "-m", "bftslam", "router", "--listen", endpoint])
    sim = None
    try:
        watcher = open_client(endpoint, 15.0)
        clock: list[float] = []
        runs: list[dict] = []
        clocked = threading.Event()

        verifier = SealVerifier(load_genesis(genesis).genesis_hash, public_key(dev_simulator_key()))

        def on_clock(key: str, payload: bytes) -> None:
            clock.append(verifier.open(key, payload).t)  # sealed by the simulator's key
            clocked.set()

        watcher.subscribe(keys.swarm_topic("clock"), on_clock)
        watcher.subscribe(keys.swarm_topic("run"), lambda k, p: runs.append(json.loads(p)))
        sim = subprocess.Popen(
            [
                sys.executable, "-m", "bftslam", "simulate", "--swarm", "svc",
                "--genesis", str(genesis), "--key", str(sim_key),
                "--duration", "2", "--speed", "50", "--forever", "--wait-for-nodes", "60",
                "--run-info", str(info), "--zenoh-mode", "client", "--connect", endpoint,
            ],
            stderr=subprocess.PIPE,
        )  # fmt: skip
        time.sleep(3.0)
        assert sim.poll() is None and not clock, "the simulator started before the nodes"
        # Stand-in nodes: the state queryables of robots 0..7.
        nodes = open_client(endpoint, 15.0)
        for robot in range(8):
            nodes.serve(keys.robot(robot, "state"), lambda query: query.finish())
        assert clocked.wait(20), "no clock after every node came up"
        deadline = time.monotonic() + 20
        while max(clock) <= 4.0 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert max(clock) > 4.0  # twice the scenario's duration: --forever goes on
        assert sim.poll() is None
        sim.send_signal(signal.SIGTERM)
        assert sim.wait(20) == 0
        nodes.close()
        watcher.close()
    finally:
        if sim is not None and sim.poll() is None:
            sim.kill()
        router.terminate()
        router.wait(20)
    assert len(runs) == 1
    run = runs[0]
    assert run["type"] == "run" and run["swarm"] == "svc" and run["robots"] == 8
    assert run["byzantine"] == [6, 7] and run["attack"] == "constant:9"
    assert run.get("duration_s") is None  # --forever: no duration (null fields are left out)
    assert run["speed"] == 50.0 and "wall_start" in run


def dev_genesis(tmp_path: Path) -> tuple[Path, Path]:
    """The genesis of swarm ``svc`` (8 robots, dev keys) and the simulator's key file."""
    genesis = tmp_path / "genesis.json"
    argv = ["genesis", "--robots", "8", "--swarm", "svc", "--out", str(genesis)]
    argv += ["--keys-dir", str(tmp_path / "keys")]
    subprocess.run([sys.executable, "-m", "bftslam", *argv], check=True, capture_output=True)
    return genesis, tmp_path / "keys" / "simulator.json"


def test_run_info_must_be_a_json_object(tmp_path: Path) -> None:
    bad = tmp_path / "run.json"
    bad.write_text("[1, 2]")
    proc = subprocess.run(
        [sys.executable, "-m", "bftslam", "simulate", "--swarm", "svc", "--run-info", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].endswith("the run info must be a JSON object")
