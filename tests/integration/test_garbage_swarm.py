"""A live swarm under a garbage storm: every node stays up, counts the drops, keeps its chain.

Real processes over real Zenoh on loopback (a router with an explicit endpoint, clients with
multicast scouting off): 4 node processes and the simulator at high speed, while this test's own
Zenoh client publishes garbage, truncated, oversized and wrong-version payloads on every key of
the swarm (swarm topics, every robot's topics, a robot that does not exist) and queries the
``chain`` and ``state`` queryables with garbage. Afterwards every node is still running, its final
status counts the drops by reason with no runtime error, the heads and state roots agree, every
stored chain re-verifies, and the chain grew at the normal pace.
"""

from __future__ import annotations

import json
import os
import random
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from bftslam.credentials import SIMULATOR_KEY_FILE, finish_command, run_sealer
from bftslam.run_config import NodeArgs
from bftslam.swarm import Supervisor, SwarmOptions, free_port, prepare
from contracts import LoopClosureProposal
from node import crypto
from node.genesis import load_genesis
from node.keys import ROBOT_TOPICS, SWARM_TOPICS, Keys
from node.ledger import Ledger
from node.messages import ClockTick, KeyframeMsg, ProximityGraph, encode_message
from node.store import BlockStore
from node.transaction import make_proposal_tx
from node.transport.zenoh_adapter import ZenohTransport
from node.wire import HeadAnnouncement, PoseGraphChunk, SyncRequest
from tests.zenoh_loopback import open_client

pytestmark = pytest.mark.integration

ROBOTS = 4
SWARM = "garbage"
DURATION_S = 240.0
SPEED = 30.0
RATE_HZ = float(os.environ.get("BFTSLAM_GARBAGE_RATE", "400"))
"""Garbage publications per second (all keys together); each node hears about half of them."""

SCENARIO = f"""
name = "garbage-storm"
n_robots = {ROBOTS}
initial_poses = []
comm_range = 100.0
"""

COV = (0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001)


def valid_samples(genesis_path: Path) -> dict[str, bytes]:
    """Valid payloads of this swarm, used only as the raw material of garbage."""
    genesis = load_genesis(genesis_path)
    chain = genesis.genesis_hash
    proposal = LoopClosureProposal("scene0", 1, 3, 2, 4, (0.5, 0.0, 0.1), COV)
    tx = make_proposal_tx(genesis, crypto.dev_key(1), 1, 0, proposal)
    ledger = Ledger(genesis)
    ledger.add_transaction(tx)
    block = ledger.build_block(1, crypto.dev_key(1), genesis.block_period_ms)
    assert block is not None
    return {
        "tx": tx.encode(),
        "block": block.encode(),
        "head": HeadAnnouncement(chain, 1, 1, block.hash, 2, ((1, 3),)).encode(),
        "posegraph": PoseGraphChunk(chain, 1, 1, (((0.5, 0.0, 0.0), COV),))
        .signed(crypto.dev_key(1))
        .encode(),
        "chain": SyncRequest(chain, 1, (ledger.genesis_block_hash,)).encode(),
        "clock": encode_message(ClockTick(1.0, SPEED)),
        "proximity": encode_message(ProximityGraph(1.0, ((0, 1),))),
        "sensor": encode_message(KeyframeMsg(1, 1, 1.0, (0.5, 0.0, 0.0), (0.5, 0.0, 0.0), COV)),
    }


JSON_TOPICS = {"clock", "proximity", "groundtruth", "run", "control", "sensor", "estimate"}


def garbage(rng: random.Random, topic: str, samples: dict[str, bytes]) -> bytes:
    """One invalid payload for ``topic``: never a valid message of any kind."""
    sample = samples.get(topic, samples["clock" if topic in JSON_TOPICS else "tx"])
    kind = rng.choice(["random", "truncated", "version", "oversized", "mutated", "hostile"])
    if kind == "random":
        return b"\xff" + rng.randbytes(rng.randrange(0, 300))
    if kind == "truncated":
        return sample[: rng.randrange(0, len(sample) - 1)]
    if kind == "version":
        if topic in JSON_TOPICS:
            return sample.replace(b'"v":1', b'"v":2')
        return sample[:1] + bytes([rng.choice([0, 2, 255])]) + sample[2:]
    if kind == "oversized":  # past every message limit (64 KiB JSON, 4 KiB tx, 1 MiB block)
        return sample + bytes(1_100_000 if rng.random() < 0.05 else 70_000)
    if kind == "hostile":
        return rng.choice(
            [b"[" * 20_000 + b"]" * 20_000, b'{"type":"clock","v":' + b"9" * 5000 + b"}"]
        )
    data = bytearray(sample)  # mutated; JSON ends in a dangling comma so it never parses
    if topic in JSON_TOPICS:
        return bytes(data[:-1]) + b"," + rng.randbytes(rng.randrange(0, 4))
    for _ in range(rng.randrange(1, 4)):
        data[rng.randrange(len(data))] ^= rng.randrange(1, 256)
    if data == sample:  # two flips of one byte cancelled out: never send the valid sample
        data[-1] ^= 0xFF
    return bytes(data)


class Watcher:
    """Our own Zenoh client: statuses, clock, and the garbage storm."""

    def __init__(self, transport: ZenohTransport, keys: Keys) -> None:
        self.transport = transport
        self.keys = keys
        self.statuses: dict[int, dict[str, Any]] = {}
        self.sim_t = 0.0
        self.lock = threading.Lock()
        self.published = 0
        self.queried = 0
        transport.subscribe(keys.all_robots("status"), self._on_status)
        transport.subscribe(keys.swarm_topic("clock"), self._on_clock)

    def _on_status(self, key: str, payload: bytes) -> None:
        parsed = self.keys.parse(key)
        try:
            status = json.loads(payload)
        except ValueError:
            return  # our own garbage on the status keys
        if parsed and parsed[0] is not None and isinstance(status, dict) and "counters" in status:
            with self.lock:
                self.statuses[parsed[0]] = status

    def _on_clock(self, key: str, payload: bytes) -> None:
        try:
            self.sim_t = max(self.sim_t, float(json.loads(payload)["t"]))
        except (ValueError, KeyError, TypeError, RecursionError):
            return  # our own garbage on the clock

    def storm(self, stop: threading.Event, samples: dict[str, bytes]) -> None:
        """Publish garbage on every key at ``RATE_HZ`` until ``stop``; query now and then."""
        rng = random.Random(7)
        keys = [self.keys.swarm_topic(t) for t in SWARM_TOPICS]
        for robot in (*range(ROBOTS), 99):
            keys += [self.keys.robot(robot, t) for t in ROBOT_TOPICS if t not in ("chain", "state")]
        start = time.monotonic()
        while not stop.is_set():
            due = start + self.published / RATE_HZ
            if (lag := due - time.monotonic()) > 0:
                stop.wait(lag)
            key = keys[self.published % len(keys)]
            self.transport.publish(key, garbage(rng, key.rsplit("/", 1)[1], samples))
            self.published += 1
            if self.published % 50 == 0:
                robot = rng.randrange(ROBOTS)
                topic = rng.choice(["chain", "state"])
                payload = garbage(rng, "chain", samples)
                self.transport.request(
                    self.keys.robot(robot, topic), payload, lambda k, p: None, timeout_s=2.0
                )
                self.queried += 1


def wait_for(condition: Any, timeout_s: float, supervisor: Supervisor, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        dead = supervisor.dead()
        assert not dead, f"{dead[0].name} died: {supervisor.tail(dead[0].name)}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


def test_swarm_survives_a_garbage_storm(tmp_path: Path) -> None:
    opts = SwarmOptions(robots=ROBOTS, byzantine=0, out=tmp_path, swarm=SWARM)
    genesis_path, keys_dir = prepare(opts.out, opts.run_config())
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(SCENARIO)
    samples = valid_samples(genesis_path)
    keys = Keys(SWARM)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    supervisor = Supervisor(tmp_path / "logs")
    client = ["--zenoh-mode", "client", "--connect", endpoint]
    stop_storm = threading.Event()
    storm: threading.Thread | None = None
    transport: ZenohTransport | None = None
    try:
        supervisor.start("router", ["router", "--listen", endpoint])
        transport = open_client(endpoint, 20.0)
        watcher = Watcher(transport, keys)
        for robot in range(ROBOTS):
            key, data = keys_dir / f"robot{robot}.json", tmp_path / f"node{robot}"
            argv = NodeArgs(robot, genesis_path, key, data, pgo_interval_s=1e6).to_argv()
            supervisor.start(f"node{robot}", argv + client)
        wait_for(lambda: len(watcher.statuses) == ROBOTS, 60, supervisor, "the nodes")
        sim_argv = ["simulate", "--swarm", SWARM, "--scenario", str(scenario), "--seed", "3"]
        sim_argv += ["--genesis", str(genesis_path), "--key", str(keys_dir / SIMULATOR_KEY_FILE)]
        sim_argv += ["--duration", str(DURATION_S), "--speed", str(SPEED)]
        sim = supervisor.start("simulator", sim_argv + client)
        wait_for(lambda: watcher.sim_t > 10.0, 30, supervisor, "the simulator")
        storm = threading.Thread(target=watcher.storm, args=(stop_storm, samples), daemon=True)
        storm_start = time.monotonic()
        storm.start()
        wait_for(lambda: sim.process.poll() is not None, 120, supervisor, "the simulation")
        stop_storm.set()
        storm.join(10)
        storm_wall = time.monotonic() - storm_start
        sim.expected_exit = True
        assert sim.process.returncode == 0, supervisor.tail("simulator")
        alive = {f"node{r}": supervisor.children[f"node{r}"].process.poll() for r in range(ROBOTS)}
        assert set(alive.values()) == {None}, alive
        with watcher.lock:
            watcher.statuses.clear()
        sealer = run_sealer(genesis_path, keys_dir)
        transport.publish(*finish_command(keys, sealer, watcher.sim_t, 0.0))
        wait_for(
            lambda: (
                len(watcher.statuses) == ROBOTS
                and all(s.get("final") for s in watcher.statuses.values())
            ),
            60,
            supervisor,
            "the final statuses",
        )
        # Late blocks: a node republishes its final status after each; let the heads agree.
        deadline = time.monotonic() + 15
        while (
            time.monotonic() < deadline
            and len({s["head"]["hash"] for s in watcher.statuses.values()}) > 1
        ):
            time.sleep(0.2)
        with watcher.lock:
            finals = dict(watcher.statuses)
    finally:
        stop_storm.set()
        if storm is not None:
            storm.join(10)
        for robot in range(ROBOTS):
            supervisor.stop(f"node{robot}")
        supervisor.stop("simulator", "SIGINT")
        if transport is not None:
            transport.close()
        supervisor.stop("router")

    report: dict[str, Any] = {
        "garbage_published": watcher.published,
        "garbage_queries": watcher.queried,
        "storm_wall_s": round(storm_wall, 2),
        "garbage_rate_hz": round(watcher.published / storm_wall, 1),
        "nodes": {},
    }
    genesis = load_genesis(genesis_path)
    heads = set()
    for robot, status in sorted(finals.items()):
        counters = status["counters"]
        if isinstance(counters, list):  # the status document's form: [{"name", "count"}, ...]
            counters = {c["name"]: c["count"] for c in counters}
        dropped = {k[len("dropped:") :]: v for k, v in counters.items() if k.startswith("dropped:")}
        report["nodes"][robot] = {
            "dropped_total": sum(dropped.values()),
            "dropped_per_s": round(sum(dropped.values()) / storm_wall, 1),
            "height": status["head"]["height"],
            "t": status["t"],
            "dropped": dropped,
        }
        assert counters.get("runtime_errors", 0) == 0, counters
        for reason in (
            "decode:tx",
            "decode:block",
            "decode:head",
            "decode:posegraph",
            # what the simulator plays is refused before it is parsed: it carries no seal
            "auth:clock:unsigned",
            "auth:proximity:unsigned",
            "auth:control:unsigned",
            "auth:sensor:unsigned",
            "decode:sync_request",
        ):
            assert dropped.get(reason, 0) > 0, (robot, reason, dropped)
        # The storm also hits robot 99's gossip keys: no node has it as a neighbour, so none
        # subscribed to them and none of that garbage reached a node process (neighbour-only
        # delivery); the neighbours' own keys are heard, garbage and all (decode drops above).
        assert counters.get("neighbour_changes", 0) >= 1, counters
        assert dropped.get("out_of_range", 0) == 0, (robot, dropped)
        # the chain kept its pace: one block per period, give or take the start-up
        assert status["head"]["height"] >= 0.8 * DURATION_S / genesis.block_period_s, status
        heads.add((status["head"]["hash"], status["state_root"]))
    assert len(heads) == 1, heads
    for robot in range(ROBOTS):
        with BlockStore(tmp_path / f"node{robot}" / "ledger.sqlite", genesis) as store:
            verdict = store.verify()
        assert verdict.fault is None, verdict.fault
        assert (verdict.ledger.head.hash.hex(), verdict.ledger.state.state_root().hex()) in heads
    (tmp_path / "garbage_report.json").write_text(json.dumps(report, indent=2))
    print(json.dumps(report, indent=2))
    if os.environ.get("BFTSLAM_GARBAGE_REPORT"):
        Path(os.environ["BFTSLAM_GARBAGE_REPORT"]).write_text(json.dumps(report, indent=2))
