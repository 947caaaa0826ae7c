"""Floods by a Byzantine robot with a valid key against one honest node, in process (issue 12).

``bench_floods(seconds)`` builds one honest ``NodeRuntime`` (robot 0 of 4, a real SQLite store,
``chain_blocks`` canonical blocks with a proposal in each) and, for ``seconds`` of wall time
each, has robot 3 (a genesis key) flood it through ``NodeRuntime.handle``, the path of a peer's
publication in range:

- ``mempool``: signed transactions at every nonce of robot 3's window, many per nonce;
- ``bad_state_root``: blocks on deep canonical parents, in descending height, with a wrong
  state root;
- ``side_blocks``: valid empty blocks on random canonical parents, several per parent;
- ``orphans``: valid signatures on unknown parents;
- ``chunks``: full pose-graph chunks at random first keyframes and contiguous ones.

Per flood: messages sent, the honest node's RSS (``/proc/self/status`` VmRSS, MB) before, at
each quarter and after, CPU seconds the node spent in ``handle`` (``time.process_time``, the
attacker's signing excluded) and CPU per message, and whether the chain still extends (an
honest block imported after the flood). Wall-clock measurement lives here, never in the node
core or in tests. The floods run faster than any radio would carry them: a minute here is many
minutes of a real link.
"""

from __future__ import annotations

import random
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from contracts import LoopClosureProposal
from node import consensus, crypto
from node.block import BLOCK_VERSION, EMPTY_ROOT, Block, BlockHeader
from node.genesis import make_dev_genesis
from node.keys import Keys
from node.ledger import Ledger
from node.mapping.pgo import optimise
from node.messages import ProximityGraph, encode_message
from node.runtime import NodeConfig, NodeRuntime
from node.store import BlockStore
from node.transaction import make_proposal_tx
from node.wire import MAX_CHUNK_KEYFRAMES, PoseGraphChunk

BYZ = 3
COVARIANCE = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 1e-4)


def rss_mb() -> float:
    """Resident set size of this process (MB)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")  # pragma: no cover - Linux only


def _proposal(sender: int, receiver: int, scene: str, kf: int) -> LoopClosureProposal:
    return LoopClosureProposal(scene, sender, kf, receiver, kf + 1, (1.0, 0.0, 0.0))


def _honest_chain(genesis: Any, blocks: int) -> list[Block]:
    ledger = Ledger(genesis)
    out = []
    for h in range(1, blocks + 1):
        sender = h % genesis.n
        nonce = ledger.state.next_nonce(sender)
        tx = make_proposal_tx(
            genesis,
            crypto.dev_key(sender),
            sender,
            nonce,
            _proposal(sender, (sender + 1) % genesis.n, f"s{h % 9}", h),
        )
        ledger.add_transaction(tx)
        signer = consensus.inturn_signer(genesis, h)
        block = ledger.build_block(signer, crypto.dev_key(signer), h * genesis.block_period_ms)
        assert block is not None and ledger.import_block(block, 2**62).accepted
        out.append(block)
    return out


class _Target:
    """The honest node under flood and the attacker's view of its chain."""

    def __init__(self, directory: Path, chain_blocks: int) -> None:
        self.genesis = genesis = make_dev_genesis(4, swarm="flood")
        self.keys = Keys("flood")
        self.store = BlockStore(directory / "ledger.sqlite", genesis)
        config = NodeConfig(robot=0, pgo_interval_s=1e9, pgo_on_finish=False)
        self.node = NodeRuntime(config, genesis, crypto.dev_key(0), self.store, optimiser=optimise)
        edges = tuple((i, j) for i in range(4) for j in range(i + 1, 4))
        self.node.handle(
            self.keys.swarm_topic("proximity"), encode_message(ProximityGraph(0, edges))
        )
        self.node.drain()
        self.chain = _honest_chain(genesis, chain_blocks)
        self.node.ctx.now = self.chain[-1].header.timestamp_ms / 1000.0 + 1.0
        for block in self.chain:
            self.node.chain.import_block(block, relay=False)
        self.node.drain()
        self.seed = crypto.dev_key(BYZ)

    def send(self, topic: str, payload: bytes) -> float:
        """Deliver robot 3's ``topic`` publication; the node's CPU seconds for it."""
        start = time.process_time()
        self.node.handle(self.keys.robot(BYZ, topic), payload)
        self.node.drain()
        return time.process_time() - start

    def header_on(self, parent: BlockHeader, state_root: bytes, salt: int) -> BlockHeader:
        height = parent.height + 1
        return BlockHeader(
            version=BLOCK_VERSION,
            chain_id=self.genesis.genesis_hash,
            height=height,
            parent_hash=parent.hash,
            timestamp_ms=parent.timestamp_ms + self.genesis.block_period_ms + salt,
            signer=BYZ,
            difficulty=consensus.expected_difficulty(self.genesis, height, BYZ),
            tx_root=EMPTY_ROOT,
            state_root=state_root,
        ).signed(self.seed)

    def deep_parent(self, rng: random.Random) -> BlockHeader:
        return self.chain[rng.randrange(0, len(self.chain) - 40)].header


def _mempool(t: _Target, rng: random.Random) -> Iterator[bytes]:
    variant = 0
    while True:
        base = t.node.ledger.state.next_nonce(BYZ)
        nonce = base + rng.randrange(0, 2 * t.node.ledger.max_nonce_ahead)
        variant += 1
        proposal = _proposal(BYZ, 0, f"flood-{variant}", 1 + variant % 1000)
        yield make_proposal_tx(t.genesis, t.seed, BYZ, nonce, proposal).encode()


def _bad_state_root(t: _Target, rng: random.Random) -> Iterator[bytes]:
    """Parents in descending height, the worst order for a state cache: no parent's ancestor
    was re-executed before (old main re-executed each from genesis)."""
    while True:
        for parent_block in reversed(t.chain[: len(t.chain) - 64]):
            parent = parent_block.header
            yield Block(t.header_on(parent, rng.randbytes(32), rng.randrange(1, 10_000))).encode()


def _side_blocks(t: _Target, rng: random.Random) -> Iterator[bytes]:
    while True:
        parent = t.deep_parent(rng)
        yield Block(t.header_on(parent, parent.state_root, rng.randrange(1, 10_000))).encode()


def _orphans(t: _Target, rng: random.Random) -> Iterator[bytes]:
    while True:
        parent = t.deep_parent(rng)
        fake = BlockHeader(
            parent.version,
            parent.chain_id,
            parent.height,
            rng.randbytes(32),
            parent.timestamp_ms,
            parent.signer,
            parent.difficulty,
            parent.tx_root,
            parent.state_root,
        )
        yield Block(t.header_on(fake, parent.state_root, 1)).encode()


def _chunks(t: _Target, rng: random.Random) -> Iterator[bytes]:
    entries = (((0.5, 0.0, 0.0), COVARIANCE),) * MAX_CHUNK_KEYFRAMES
    contiguous = 1
    while True:
        if rng.random() < 0.5:
            first = contiguous
            contiguous += MAX_CHUNK_KEYFRAMES
        else:
            first = rng.randrange(1, 2**32 - MAX_CHUNK_KEYFRAMES)
        chunk = PoseGraphChunk(t.genesis.genesis_hash, BYZ, first, entries).signed(t.seed)
        yield chunk.encode()


FLOODS: dict[str, tuple[str, Callable[[_Target, random.Random], Iterator[bytes]]]] = {
    "mempool": ("tx", _mempool),
    "bad_state_root": ("block", _bad_state_root),
    "side_blocks": ("block", _side_blocks),
    "orphans": ("block", _orphans),
    "chunks": ("posegraph", _chunks),
}


def bench_flood(
    name: str, seconds: float, chain_blocks: int = 500, seed: int = 1
) -> dict[str, Any]:
    """One flood (``FLOODS``) against a fresh honest node; see the module docstring."""
    topic, make = FLOODS[name]
    rng = random.Random(seed)
    with tempfile.TemporaryDirectory(prefix="bftslam-flood-") as tmp:
        target = _Target(Path(tmp), chain_blocks)
        before = rss_mb()
        samples = []
        cpu = 0.0
        sent = 0
        start = time.monotonic()
        quarter = 1
        messages = make(target, rng)
        while (elapsed := time.monotonic() - start) < seconds:
            cpu += target.send(topic, next(messages))
            sent += 1
            if elapsed >= quarter * seconds / 4:
                samples.append(round(rss_mb() - before, 1))
                quarter += 1
        after = rss_mb()
        ledger = target.node.ledger
        height = ledger.head.height
        honest = Ledger(target.genesis)
        for block in target.chain:
            honest.import_block(block, 2**62)
        signer = next(s for s in (1, 2, 0) if honest.can_sign(s))
        tip = honest.build_block(signer, crypto.dev_key(signer), ledger.head.timestamp_ms + 5000)
        assert tip is not None
        target.node.ctx.now = tip.header.timestamp_ms / 1000.0
        target.node.handle(target.keys.robot(signer, "block"), tip.encode())
        extends = target.node.ledger.head.hash == tip.hash
        drops = {
            k.removeprefix("dropped:"): v
            for k, v in target.node.counters.items()
            if k.startswith("dropped:")
        }
        target.store.close()
    return {
        "flood": name,
        "seconds": seconds,
        "chain_blocks": chain_blocks,
        "messages": sent,
        "rss_before_mb": round(before, 1),
        "rss_growth_mb": round(after - before, 1),
        "rss_growth_by_quarter_mb": samples,
        "node_cpu_s": round(cpu, 2),
        "node_cpu_ms_per_message": round(1000.0 * cpu / max(1, sent), 3),
        "head_height": height,
        "chain_extends_after": extends,
        "drops": drops,
        "mempool": len(ledger.mempool_transactions()),
        "blocks_in_tree": ledger.block_count,
        "orphans": ledger.orphan_count,
    }


def bench_floods(seconds: float = 60.0, chain_blocks: int = 500) -> list[dict[str, Any]]:
    """Every flood of ``FLOODS`` for ``seconds`` each."""
    return [bench_flood(name, seconds, chain_blocks) for name in FLOODS]


# -- live: a process swarm over Zenoh ------------------------------------------------------------


class _RssSeries:
    """Every second, the RSS (MB) of each ``bftslam node --id N`` process on this machine that
    descends from this process: ``series[robot] = [(wall s, MB), ...]``."""

    def __init__(self) -> None:
        import threading

        self.series: dict[int, list[tuple[float, float]]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._start = time.monotonic()

    def __enter__(self) -> _RssSeries:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        import os

        me = os.getpid()
        while not self._stop.wait(1.0):
            for entry in os.scandir("/proc"):
                if entry.name.isdigit():
                    self._sample(int(entry.name), me)

    def _sample(self, pid: int, me: int) -> None:
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            if b"node" not in argv or b"--id" not in argv or not self._descends(pid, me):
                return
            robot = int(argv[argv.index(b"--id") + 1])
            status = Path(f"/proc/{pid}/status").read_text()
        except (OSError, ValueError, IndexError):
            return
        for line in status.splitlines():
            if line.startswith("VmRSS:"):
                mb = int(line.split()[1]) / 1024.0
                self.series.setdefault(robot, []).append((time.monotonic() - self._start, mb))

    @staticmethod
    def _descends(pid: int, ancestor: int) -> bool:
        for _ in range(8):
            try:
                stat = Path(f"/proc/{pid}/stat").read_text()
            except OSError:
                return False
            pid = int(stat.rsplit(")", 1)[1].split()[1])
            if pid == ancestor:
                return True
            if pid <= 1:
                return False
        return False


def bench_live_flood(
    attack: str = "flood:8", duration: float = 600.0, speed: float = 5.0, robots: int = 4
) -> dict[str, Any]:
    """``bftslam swarm`` of ``robots`` processes, the last one Byzantine with ``attack``
    (proximity filter off, so every node gets the whole flood): each honest node's RSS growth
    from 20 s of wall time after its start to the end (MB), and the run's summary figures."""
    from bftslam.swarm import SwarmOptions, run_swarm

    with tempfile.TemporaryDirectory(prefix="bftslam-live-flood-") as tmp, _RssSeries() as rss:
        started = time.monotonic()
        summary = run_swarm(
            SwarmOptions(
                robots=robots,
                byzantine=1,
                attack=attack,
                duration=duration,
                speed=speed,
                out=Path(tmp) / "swarm",
                seed=1,
                dashboard_port=None,
                no_proximity_filter=True,
            )
        )
        wall = time.monotonic() - started
    growth = {}
    for robot, points in sorted(rss.series.items()):
        if robot == robots - 1 or not points:
            continue
        t0 = points[0][0]
        base = next((mb for t, mb in points if t >= t0 + 20.0), points[0][1])
        growth[robot] = {
            "rss_at_20s_mb": round(base, 1),
            "rss_max_mb": round(max(mb for _, mb in points), 1),
            "growth_mb": round(max(mb for _, mb in points) - base, 1),
            "wall_s_sampled": round(points[-1][0] - t0, 1),
        }
    return {
        "attack": attack,
        "robots": robots,
        "duration_s": duration,
        "speed": speed,
        "wall_s": round(wall, 1),
        "honest_rss": growth,
        "summary": {k: v for k, v in summary.items() if not isinstance(v, (list, dict))},
        "chain": summary.get("chain"),
        "loop_closures": summary.get("loop_closures"),
    }


if __name__ == "__main__":  # pragma: no cover - a manual run
    import json
    import sys

    if sys.argv[1:2] == ["live"]:
        attack = sys.argv[2] if len(sys.argv) > 2 else "flood:8"
        sim_s = float(sys.argv[3]) if len(sys.argv) > 3 else 600.0
        print(json.dumps(bench_live_flood(attack, sim_s)), flush=True)
        raise SystemExit(0)
    secs = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    names = sys.argv[2:] or list(FLOODS)
    for flood in names:
        print(json.dumps(bench_flood(flood, secs)), flush=True)
