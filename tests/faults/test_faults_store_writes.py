"""Writes that fail: the store still loads, and nothing is gossiped that was not persisted.

Old main: one failed block write left its children stored without it, and the next start
refused the store (``missing_parent``); an own transaction was queued for gossip before the
mempool write that could fail.
"""

import contextlib
from pathlib import Path

import pytest

from node import crypto
from node.block import Block
from node.errors import StoreError
from node.genesis import make_dev_genesis
from node.keys import Keys
from node.ledger import Ledger
from node.mapping.pgo import optimise
from node.messages import LoopClosureMeasurement, ProximityGraph
from node.runtime import NodeConfig, NodeRuntime
from node.runtime.actions import Publish
from node.store import BlockStore
from tests.sealing import seal

KEYS = Keys("w")
GENESIS = make_dev_genesis(4, swarm="w")
COVARIANCE = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 1e-4)


class FailingStore(BlockStore):
    """A real SQLite store whose chosen writes fail, as a full disk would."""

    fail_puts: set[int]
    fail_mempool = False

    def put_block(self, block: Block) -> None:
        if block.height in self.fail_puts:
            self.fail_puts.discard(block.height)
            raise StoreError(f"{self.path}: database or disk is full")
        super().put_block(block)

    def save_mempool(self, txs: object) -> None:
        if self.fail_mempool:
            raise StoreError(f"{self.path}: database or disk is full")
        super().save_mempool(txs)  # type: ignore[arg-type]


def node(store: BlockStore) -> NodeRuntime:
    config = NodeConfig(robot=0, pgo_interval_s=1e9, pgo_on_finish=False)
    runtime = NodeRuntime(config, GENESIS, crypto.dev_key(0), store, optimiser=optimise)
    key = KEYS.swarm_topic("proximity")
    runtime.handle(key, seal(GENESIS, key, ProximityGraph(0.0, ())))
    runtime.drain()
    return runtime


def chain(n: int) -> list[Block]:
    ledger = Ledger(GENESIS)
    out = []
    for h in range(1, n + 1):
        signer = h % 4
        block = ledger.build_block(signer, crypto.dev_key(signer), h * GENESIS.block_period_ms)
        assert block is not None and ledger.import_block(block, 2**62).accepted
        out.append(block)
    return out


def test_a_failed_block_write_leaves_a_loadable_store(tmp_path: Path) -> None:
    blocks = chain(6)
    with FailingStore(tmp_path / "ledger.sqlite", GENESIS) as store:
        store.fail_puts = {3}
        runtime = node(store)
        runtime.ctx.now = 1000.0  # the blocks' times have passed (no clock tick: no producing)
        for block in blocks:
            with contextlib.suppress(StoreError):  # the service loop survives a failed handler
                runtime.chain.import_block(block, relay=False)
        assert runtime.ledger.head.height == 6
        assert runtime.counters["dropped:store:put_block"] == 1
    with BlockStore(tmp_path / "ledger.sqlite", GENESIS) as store:
        reloaded = store.load_ledger()  # old main: StoreCorrupted, missing_parent
        assert reloaded.head.hash == blocks[-1].hash
        assert store.block_count() == 6


def test_an_own_transaction_is_not_gossiped_before_it_is_persisted(tmp_path: Path) -> None:
    with FailingStore(tmp_path / "ledger.sqlite", GENESIS) as store:
        store.fail_puts = set()
        runtime = node(store)
        store.fail_mempool = True
        msg = LoopClosureMeasurement(
            1.0, "s0", 0, 1, 1, 2, (1.0, 0.0, 0.0), COVARIANCE,
            (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), "d0",
        )  # fmt: skip
        with pytest.raises(StoreError):
            runtime.handle(KEYS.robot(0, "sensor"), seal(GENESIS, KEYS.robot(0, "sensor"), msg))
        tx_key = KEYS.robot(0, "tx")
        assert [a for a in runtime.drain() if isinstance(a, Publish) and a.key == tx_key] == []
        store.fail_mempool = False
        runtime.handle(KEYS.robot(0, "sensor"), seal(GENESIS, KEYS.robot(0, "sensor"), msg))
        published = [a for a in runtime.drain() if isinstance(a, Publish) and a.key == tx_key]
        stored = {tx.encode() for tx in store.load_mempool()}
        assert len(published) == 2  # the first goes out with the write that persisted it
        assert {a.payload for a in published} == stored
