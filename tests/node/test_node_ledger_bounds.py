"""Ledger bounds against a Byzantine signer (issue 12, item 3): what one bad block may cost.

A block with a bad state root on a deep parent re-executed the chain from genesis (1,401
re-executions, 23 s of CPU for one 300-byte block), and the same invalid block could be
replayed forever.
"""

from __future__ import annotations

import pytest
from node_scenarios import FAR, forge, genesis4, produce, tx

from node import wire
from node.block import Block
from node.ledger import Ledger
from node.transaction import Transaction

G = genesis4()


@pytest.fixture(scope="module")
def long_chain() -> Ledger:
    """200 blocks with a transaction in every one."""
    ledger = Ledger(G)
    for h in range(1, 201):
        produce(ledger, txs=[tx(G, h % 4, h // 4)])
    return ledger


def replica(source: Ledger, **kwargs: int) -> Ledger:
    ledger = Ledger(G, **kwargs)
    for h in range(1, source.head.height + 1):
        block = source.canonical_block(h)
        assert block is not None
        assert ledger.import_block(block, FAR).accepted
    return ledger


def executions(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Count ``Ledger._execute`` calls (one per block re-executed or validated)."""
    calls: list[int] = []
    original = Ledger._execute

    def counting(self: Ledger, block: Block, *args: object, **kwargs: object) -> object:
        calls.append(block.height)
        return original(self, block, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Ledger, "_execute", counting)
    return calls


def bad_root_on(source: Ledger, parent_height: int) -> Block:
    """A block signed by a valid key on canonical block ``parent_height``, bad state root."""
    fork = Ledger(G)
    for h in range(1, parent_height + 1):
        block = source.canonical_block(h)
        assert block is not None
        fork.import_block(block, FAR)
    signer = next(s for s in range(4) if fork.can_sign(s))
    good = produce(fork, signer=signer, import_it=False)
    return forge(good, signer, state_root=bytes(32))


def test_bad_state_root_on_a_deep_parent_costs_bounded_re_execution(
    long_chain: Ledger, monkeypatch: pytest.MonkeyPatch
) -> None:
    ledger = replica(long_chain)
    bad = bad_root_on(long_chain, 130)  # the state cache holds only the last 64 states
    calls = executions(monkeypatch)
    res = ledger.import_block(bad, FAR)
    assert res.status == "invalid" and res.reason == "bad_state_root"
    assert len(calls) <= 33  # one checkpoint interval and the block itself; was 131
    assert ledger.head.height == 200


def test_an_invalid_block_is_remembered(
    long_chain: Ledger, monkeypatch: pytest.MonkeyPatch
) -> None:
    ledger = replica(long_chain)
    bad = bad_root_on(long_chain, 190)
    assert ledger.import_block(bad, FAR).reason == "bad_state_root"
    calls = executions(monkeypatch)
    for _ in range(100):
        res = ledger.import_block(bad, FAR)
        assert res.status == "invalid" and res.reason == "bad_state_root"
    assert calls == []  # replays cost a lookup, no re-execution
    assert ledger.rejected_blocks["bad_state_root"] == 101


def test_the_invalid_memo_is_bounded() -> None:
    ledger = Ledger(G, max_invalid_memo=4)
    good = produce(Ledger(G), import_it=False)
    bad = [forge(good, 1, state_root=bytes([i]) * 32) for i in range(10)]
    for block in bad:
        assert ledger.import_block(block, FAR).reason == "bad_state_root"
    assert ledger.invalid_memo_size == 4


def test_a_malleated_copy_does_not_poison_the_genuine_block() -> None:
    """tx ids exclude signatures: a copy with a broken tx signature has the block's hash."""
    producer = Ledger(G)
    good = produce(producer, txs=[tx(G, 0, 0)], import_it=False)
    t = good.transactions[0]
    broken = Transaction(t.kind, t.chain_id, t.sender, t.nonce, t.payload, bytes(64))
    copy = Block(good.header, (broken,))
    assert copy.hash == good.hash
    ledger = Ledger(G)
    for _ in range(2):
        assert ledger.import_block(copy, FAR).reason == "bad_tx"
    assert ledger.import_block(good, FAR).status == "extended"


def test_a_future_timestamp_is_not_remembered_as_invalid() -> None:
    ledger = Ledger(G)
    good = produce(Ledger(G), import_it=False)
    early_now = good.header.timestamp_ms - G.max_future_drift_ms - 1
    assert ledger.import_block(good, early_now).reason == "timestamp"
    assert ledger.import_block(good, FAR).status == "extended"


def test_checkpoints_keep_state_roots(long_chain: Ledger) -> None:
    """Re-execution from a checkpoint gives the stored state roots (determinism)."""
    ledger = replica(long_chain, state_cache_size=1)
    for h in (1, 31, 32, 33, 100, 130, 199):
        block = long_chain.canonical_block(h)
        assert block is not None
        state = ledger.state_at(block.hash)
        assert state is not None and state.state_root() == block.header.state_root


# -- orphans and sync replies ---------------------------------------------------------------------


def test_orphans_expire() -> None:
    """Old main kept pooled orphans forever: a full pool then refused every honest orphan."""
    source = Ledger(G)
    b1 = produce(source)
    b2 = produce(source)
    ledger = Ledger(G, orphan_ttl_ms=60_000)
    assert ledger.import_block(b2, 1_000).status == "orphan"
    assert ledger.orphan_count == 1
    ledger.import_block(b1, 61_000)  # within the TTL: b2 connects
    assert ledger.head.hash == b2.hash
    late = Ledger(G, orphan_ttl_ms=60_000)
    assert late.import_block(b2, 1_000).status == "orphan"
    other = produce(Ledger(G), signer=0, import_it=False)  # any later import expires it
    late.import_block(other, 61_001)
    assert late.orphan_count == 0 and late.expired_orphans == 1
    assert late.import_block(b1, 61_002).status in ("extended", "reorg")
    assert late.block(b2.hash) is None


def test_orphans_per_signer_are_capped() -> None:
    """One signer's orphans (any parent it likes) cannot fill the pool for the others."""
    ledger = Ledger(G, max_orphans=8)
    junk = [
        forge(produce(Ledger(G), import_it=False), 1, parent_hash=bytes([i]) * 32)
        for i in range(1, 9)
    ]
    verdicts = [ledger.import_block(b, FAR).reason for b in junk]
    assert verdicts.count("orphan_quota") == 8 - ledger.max_orphans_per_signer
    honest = produce(produce_chain(2), import_it=False)
    assert ledger.import_block(honest, FAR).status == "orphan"
    assert ledger.import_block(honest, FAR).reason is None


def produce_chain(n: int) -> Ledger:
    ledger = Ledger(G)
    for _ in range(n):
        produce(ledger)
    return ledger


def test_a_sync_reply_fits_what_the_requester_accepts(
    long_chain: Ledger, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Replies reached 17 MiB while the requester refuses more than 8 MiB: a lagging node could
    never sync that range. Here the requester's limit is a few blocks."""
    monkeypatch.setattr(wire, "MAX_SYNC_REPLY_BYTES", 4_000)
    follower = Ledger(G)
    truncated = 0
    for _ in range(200):
        blocks = long_chain.blocks_after_locator(follower.locator(), wire.MAX_SYNC_BLOCKS)
        if not blocks:
            break
        payload = wire.encode_sync_reply(blocks)
        assert len(payload) <= 4_000
        got = wire.decode_sync_reply(payload, G.max_block_txs, G.max_tx_bytes)
        assert 0 < len(got) <= len(blocks)
        truncated += len(got) < len(blocks)
        follower.import_blocks(got, FAR)
    assert follower.head.hash == long_chain.head.hash
    assert truncated > 0


def test_re_execution_is_budgeted_per_signer(
    long_chain: Ledger, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A flood of blocks on deep parents, each needing re-execution of ancestors, costs one
    signer at most its budget (then a refill per block period); a block on the head or on a
    cached state costs nothing, so honest traffic never meets the budget."""
    ledger = replica(long_chain, state_cache_size=8)
    now = long_chain.head.timestamp_ms + 1000
    flood = [bad_root_on_fast(long_chain, p, signer=3) for p in range(150, 30, -4)]
    calls = executions(monkeypatch)
    reasons = [ledger.import_block(b, now).reason for b in flood]
    assert "reexec_budget" in reasons
    budget = ledger.reexec_budget
    assert len(calls) - reasons.count("bad_state_root") <= budget  # ancestors re-executed
    # the budget refills with time, and a refused block is not remembered as invalid
    refused = flood[reasons.index("reexec_budget")]
    later = now + 10 * G.block_period_ms
    assert ledger.import_block(refused, later).reason == "bad_state_root"


def bad_root_on_fast(source: Ledger, parent_height: int, signer: int) -> Block:
    """``bad_root_on`` without replaying the chain: an empty block by ``signer``."""
    from node_scenarios import seed

    from node import consensus
    from node.block import BLOCK_VERSION, EMPTY_ROOT, BlockHeader

    parent = source.canonical_block(parent_height)
    assert parent is not None
    header = BlockHeader(
        version=BLOCK_VERSION,
        chain_id=G.genesis_hash,
        height=parent_height + 1,
        parent_hash=parent.hash,
        timestamp_ms=parent.header.timestamp_ms + G.block_period_ms + 3,
        signer=signer,
        difficulty=consensus.expected_difficulty(G, parent_height + 1, signer),
        tx_root=EMPTY_ROOT,
        state_root=bytes(32),
    ).signed(seed(signer))
    return Block(header, ())
