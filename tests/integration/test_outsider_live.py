"""An outsider against a live multi-process swarm over Zenoh with access control on.

Two runs of the same 4-robot ``bftslam swarm`` (seed, scenario, duration): undisturbed, and
under attack. During the attacked run:

- a client with no credentials tries to connect (the router refuses it);
- a client with robot 1's Zenoh credentials puts forged clock, control, proximity and sensor
  messages (the router drops them: not its keys) and garbage on its own gossip keys (the nodes
  drop it);
- a client with the *simulator's Zenoh credentials* (its network identity stolen, not its
  signing key) puts the forged clock (t = 1e7), ``finish``, a proximity graph with a 60 s delay,
  a keyframe near 2^32 and a loop-closure triangle at a scene nobody visited, unsigned and
  sealed by its own key: the router lets them through and every node's seal check drops them.

The chain must keep growing at >= 80 % of the undisturbed run's height, no forged loop closure
may even be proposed, and every node counts the refused seals. The figures are written to
``outsider_report.json`` and printed (``BFTSLAM_OUTSIDER_REPORT``: a copy there).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from node import crypto
from node.genesis import load_genesis
from node.keys import Keys
from node.messages import (
    ClockTick,
    ControlCommand,
    KeyframeMsg,
    LoopClosureMeasurement,
    ProximityGraph,
    encode_message,
)
from node.sealed import Sealer
from node.store import BlockStore
from node.transport.zenoh_adapter import TransportError, ZenohSettings, ZenohTransport
from runfiles.recording import read_run

pytestmark = pytest.mark.integration

ROBOTS = 4
DURATION_S = 240.0
SPEED = 8.0
SWARM = "swarm"  # bftslam swarm's own id
FORGED_SCENE = "forged-scene"
COV = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 1e-4)
RATE_HZ = 20.0


def launch(out: Path) -> subprocess.Popen[bytes]:
    argv = [
        sys.executable, "-m", "bftslam", "swarm", "--robots", str(ROBOTS), "--byzantine", "0",
        "--duration", str(DURATION_S), "--speed", str(SPEED), "--seed", "5",
        "--scenario", "demo", "--no-dashboard", "--out", str(out),
    ]  # fmt: skip
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def wait_done(proc: subprocess.Popen[bytes], timeout_s: float) -> str:
    try:
        _, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    text = err.decode(errors="replace")
    assert proc.returncode == 0, text[-3000:]
    return text


def final_height(out: Path) -> int:
    genesis = load_genesis(out / "genesis.json")
    with BlockStore(out / "node0" / "ledger.sqlite", genesis) as store:
        return store.load_ledger(mempool=False).head.height


def forged_records(out: Path) -> list[Any]:
    genesis = load_genesis(out / "genesis.json")
    records = []
    for robot in range(ROBOTS):
        with BlockStore(out / f"node{robot}" / "ledger.sqlite", genesis) as store:
            contract = store.load_ledger(mempool=False).state.contract
            records += [r for r in contract.records if r.proposal.scene == FORGED_SCENE]
    return records


def last_counters(out: Path) -> dict[int, dict[str, int]]:
    counters: dict[int, dict[str, int]] = {}
    for topic, _, record in read_run(out / "run.mcap"):
        parts = topic.split("/")
        if len(parts) == 5 and parts[4] == "status":
            raw = record.get("counters")  # recorded as [{"name": ..., "count": ...}, ...]
            if isinstance(raw, list):
                counters[int(parts[3])] = {c["name"]: c["count"] for c in raw}
            elif isinstance(raw, dict):
                counters[int(parts[3])] = raw
    return counters


def session(config: Path) -> ZenohTransport:
    return ZenohTransport(ZenohSettings(config_file=str(config)))


class Outsider:
    """The attack clients of one run, publishing until ``stop``."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.keys = Keys(SWARM)
        self.genesis = load_genesis(out / "genesis.json")
        # Its own key: it can sign, but it is not the genesis's simulator_key.
        self.sealer = Sealer(crypto.sha256(b"outsider"), self.genesis.genesis_hash)
        self.sent = 0
        self.refused_connections = 0
        self.stop = threading.Event()

    def forgeries(self, t: float) -> list[tuple[str, bytes]]:
        k = self.keys
        clock, control, proximity = (k.swarm_topic(n) for n in ("clock", "control", "proximity"))
        edges = tuple((i, j) for i in range(ROBOTS) for j in range(i + 1, ROBOTS))
        messages: list[tuple[str, Any]] = [
            (clock, ClockTick(1e7, 1.0)),
            (control, ControlCommand("finish", t, 1.0)),
            (proximity, ProximityGraph(t, edges, 60.0)),
        ]
        for r in range(ROBOTS):  # a keyframe far beyond every robot's chain
            far = KeyframeMsg(r, 2**32 - 2, t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), COV)
            messages.append((k.robot(r, "sensor"), far))
        for a, b in ((0, 1), (1, 2), (2, 0)):  # a triangle at a scene nobody visited
            m = LoopClosureMeasurement(
                t, FORGED_SCENE, a, 1, b, 1, (1.0, 0.0, 0.0), COV, (0, 0, 0), (1, 0, 0), "x"
            )
            messages.append((k.robot(a, "sensor"), m))
        out = []
        for key, msg in messages:
            out.append((key, encode_message(msg)))  # unsigned
            out.append((key, self.sealer.seal(key, msg)))  # sealed by the wrong key
        return out

    def run(self) -> None:
        access = self.out / "zenoh"
        endpoint = json.loads((access / "robot1.json5").read_text())["connect"]["endpoints"][0]
        try:
            ZenohTransport(ZenohSettings(mode="client", connect=(endpoint,)))
        except TransportError:
            self.refused_connections += 1
        as_sim = session(access / "simulator.json5")  # the simulator's network identity
        as_robot = session(access / "robot1.json5")  # robot 1's network identity
        try:
            t = 0.0
            while not self.stop.is_set():
                t += 1.0
                for key, payload in self.forgeries(t):
                    as_sim.publish(key, payload)
                    as_robot.publish(key, payload)  # not its keys: the router drops them
                    self.sent += 2
                for topic in ("tx", "block", "head", "posegraph"):
                    as_robot.publish(self.keys.robot(1, topic), b"\x54\x01forged" + bytes(64))
                    self.sent += 1
                self.stop.wait(1.0 / RATE_HZ)
        finally:
            as_sim.close()
            as_robot.close()


def test_an_outsider_cannot_steer_a_live_swarm(tmp_path: Path) -> None:
    calm_out, attacked_out = tmp_path / "calm", tmp_path / "attacked"
    wait_done(launch(calm_out), 600)
    calm = final_height(calm_out)

    proc = launch(attacked_out)
    deadline = time.monotonic() + 120
    while not (attacked_out / "logs" / "simulator.log").exists():
        assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
        assert time.monotonic() < deadline, "the attacked swarm did not start"
        time.sleep(0.2)
    outsider = Outsider(attacked_out)
    thread = threading.Thread(target=outsider.run, daemon=True)
    started = time.monotonic()
    thread.start()
    try:
        wait_done(proc, 600)
    finally:
        outsider.stop.set()
        thread.join(20)
    attack_wall = time.monotonic() - started
    attacked = final_height(attacked_out)
    counters = last_counters(attacked_out)
    refused = {
        robot: {k: v for k, v in c.items() if k.startswith("dropped:auth:")}
        for robot, c in sorted(counters.items())
    }
    report = {
        "robots": ROBOTS,
        "duration_s": DURATION_S,
        "speed": SPEED,
        "undisturbed_height": calm,
        "attacked_height": attacked,
        "growth_ratio": round(attacked / calm, 3) if calm else None,
        "forged_messages_sent": outsider.sent,
        "forged_per_s": round(outsider.sent / attack_wall, 1),
        "connections_without_credentials_refused": outsider.refused_connections,
        "seal_refusals_per_node": refused,
    }
    text = json.dumps(report, indent=2)
    (tmp_path / "outsider_report.json").write_text(text)
    print(text)
    if os.environ.get("BFTSLAM_OUTSIDER_REPORT"):
        Path(os.environ["BFTSLAM_OUTSIDER_REPORT"]).write_text(text)
    assert outsider.refused_connections == 1
    assert calm > 0 and attacked >= 0.8 * calm, report
    assert forged_records(attacked_out) == []  # not even proposed, so never validated
    for robot in range(ROBOTS):
        got = refused.get(robot, {})
        for topic in ("clock", "control", "proximity", "sensor"):
            assert any(k.startswith(f"dropped:auth:{topic}:") for k in got), (robot, got)
