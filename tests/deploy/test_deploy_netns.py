"""Multi-host stand-in: the swarm across network namespaces (deploy/netns_swarm.py).

A router in one namespace, two node groups in two others, joined only by veth pairs to the
router's namespace (no forwarding): blocks and transactions of one group can reach the other
only through the router, as between separate machines. Real processes, explicit endpoints,
multicast scouting off. Needs root and ``ip netns``; skipped otherwise.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from node.genesis import load_genesis
from node.store import BlockStore

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "deploy" / "netns_swarm.py"
DENSE = ROOT / "deploy" / "scenarios" / "dense.toml"


def load_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("netns_swarm", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("netns_swarm", module)  # its dataclasses look themselves up there
    spec.loader.exec_module(module)
    return module


REASON = load_script().netns_available()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    if REASON is not None:
        pytest.skip(REASON)
    out = tmp_path_factory.mktemp("netns") / "run"
    proc = subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--groups=2",
            "--duration=600",
            "--speed=30",
            f"--scenario={DENSE}",
            f"--out={out}",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out, json.loads(proc.stdout)


def chains(out: Path) -> dict[int, list]:
    """Every robot's canonical chain (blocks above genesis), read from its SQLite store."""
    genesis = load_genesis(out / "genesis.json")
    result = {}
    for robot in range(8):
        with BlockStore(out / f"node{robot}" / "ledger.sqlite", genesis) as store:
            verdict = store.verify()
            assert verdict.fault is None, robot
            ledger = verdict.ledger
            result[robot] = [ledger.canonical_block(h) for h in range(1, ledger.head.height + 1)]
    return result


def groups(out: Path) -> list[set[int]]:
    topology = json.loads((out / "netns.json").read_text())
    return [set(g["robots"]) for g in topology["groups"].values()]


def test_two_groups_in_their_own_namespaces(run: tuple[Path, dict]) -> None:
    out, _ = run
    topology = json.loads((out / "netns.json").read_text())
    assert len(topology["groups"]) == 2
    assert groups(out) == [{0, 1, 2, 3}, {4, 5, 6, 7}]
    endpoints = {g["router_endpoint"] for g in topology["groups"].values()}
    assert len(endpoints) == 2  # each group reaches the router on its own link


def test_chains_agree_across_namespaces(run: tuple[Path, dict]) -> None:
    out, summary = run
    assert summary["chain"]["heads_agree"] is True
    assert summary["chain"]["state_roots_agree"] is True
    assert summary["chain"]["height"] > 20
    heads = {tuple(b.hash for b in chain) for chain in chains(out).values()}
    assert len(heads) == 1


def test_blocks_and_transactions_cross_between_namespaces(run: tuple[Path, dict]) -> None:
    out, _ = run
    first, second = groups(out)
    for robot, chain in chains(out).items():
        mine, theirs = (first, second) if robot in first else (second, first)
        signers = {b.header.signer for b in chain}
        senders = {tx.sender for b in chain for tx in b.transactions}
        assert signers & theirs, f"robot {robot} holds no block signed in the other namespace"
        assert senders & theirs, f"robot {robot} holds no transaction sent from the other one"
        # ... and transactions of its own group signed into blocks by the other group.
        assert any(
            b.header.signer in theirs and any(tx.sender in mine for tx in b.transactions)
            for b in chain
        ), f"no block from the other namespace carries a transaction of robot {robot}'s group"


def test_namespaces_are_gone(run: tuple[Path, dict]) -> None:
    out, _ = run
    prefix = json.loads((out / "netns.json").read_text())["prefix"]
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert prefix not in listed
