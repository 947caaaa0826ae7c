"""A node whose chain stalls keeps every loop closure it measures: what the mempool's nonce
window cannot take yet waits in its backlog (persisted with the mempool, so kill -9 loses
nothing) and goes out as the chain moves on."""

from contracts import RefusalReason, Status
from node import crypto
from node.genesis import make_dev_genesis
from node.keys import Keys
from node.mapping.pgo import optimise
from node.messages import ClockTick, LoopClosureMeasurement, Message, ProximityGraph
from node.runtime import NodeConfig, NodeRuntime
from node.store import BlockStore
from tests.sealing import seal

KEYS = Keys("b")
COVARIANCE = (0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 1e-4)


def send(runtime: NodeRuntime, key: str, msg: Message) -> None:
    runtime.handle(key, seal(runtime.genesis, key, msg))


def node(genesis, store=None):
    config = NodeConfig(robot=0, pgo_interval_s=1e9, pgo_on_finish=False)
    runtime = NodeRuntime(config, genesis, crypto.dev_key(0), store, optimiser=optimise)
    graph = ProximityGraph(0.0, ())
    send(runtime, KEYS.swarm_topic("proximity"), graph)
    return runtime


def measure(runtime, count):
    for k in range(count):
        msg = LoopClosureMeasurement(
            1.0, f"s{k}", 0, 1, 1, k + 1, (1.0, 0.0, 0.0), COVARIANCE,
            (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), f"d{k}",
        )  # fmt: skip
        send(runtime, KEYS.robot(0, "sensor"), msg)


def clock(runtime, until, step=1.0):
    t = runtime.now
    while t < until:
        t += step
        send(runtime, KEYS.swarm_topic("clock"), ClockTick(t, 1.0))
        runtime.drain()


def own_drops(runtime):
    return {k: v for k, v in runtime.counters.items() if k.startswith("dropped:own_tx")}


def test_a_stalled_chain_backlogs_own_proposals_and_a_restart_keeps_them(tmp_path):
    # Alone among eight authorities, robot 0 may sign one block in five: its chain stalls.
    genesis = make_dev_genesis(8, swarm="b")
    window = 64 + 1
    with BlockStore(tmp_path / "ledger.sqlite", genesis) as store:
        first = node(genesis, store)
        measure(first, 150)
        clock(first, 60.0)
        assert own_drops(first) == {}
        assert len(first.ledger.mempool_transactions()) <= window
        assert first.counters["own_tx_backlogged"] >= 150 - window
        held = len(first.ledger.mempool_transactions()) + len(first.backlog.pending)
        assert held + first.ledger.state.next_nonce(0) == 150
    # kill -9: no finish(); the new process opens the same store.
    with BlockStore(tmp_path / "ledger.sqlite", genesis) as store:
        second = node(genesis, store)
        assert len(second.ledger.mempool_transactions()) + len(second.backlog.pending) == held
        measure(second, 1)
        nonces = sorted(
            tx.nonce for tx in (*second.ledger.mempool_transactions(), *second.backlog.pending)
        )
        assert nonces == list(range(150 - held, 151))


def test_the_backlog_drains_into_blocks_as_the_chain_moves(tmp_path):
    # Robot 0 may sign every block: its chain grows, 256 transactions a block at most.
    genesis = make_dev_genesis(2, swarm="b", signer_limit=1)
    runtime = node(genesis)
    measure(runtime, 400)
    assert runtime.counters["own_tx_backlogged"] == 400 - 65
    clock(runtime, 200.0)
    records = runtime.ledger.state.contract.records
    assert len(records) == 400 and all(r.proposal.sender == 0 for r in records)
    assert not runtime.backlog.pending and not runtime.ledger.mempool_transactions()
    assert own_drops(runtime) == {}
    # All recorded by the contract (past the initial balance of 100 stakes, refused as broke).
    assert [r.proposal.scene for r in records] == [f"s{k}" for k in range(400)]
    assert all(
        r.status is Status.PENDING or r.reason is RefusalReason.INSUFFICIENT_BALANCE
        for r in records
    )
