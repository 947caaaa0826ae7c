"""Ledger: block validation rules, replay, forks and reorgs, equivocation, sync helpers."""

from __future__ import annotations

import dataclasses
import itertools

import pytest
from node_scenarios import FAR, forge, genesis4, produce, proposal, seed, tx, with_txs

from contracts import Status
from node import consensus, crypto
from node.block import Block
from node.errors import NodeError
from node.ledger import Ledger, genesis_block
from node.transaction import make_proposal_tx

G = genesis4()
P = G.block_period_ms


def chain(n: int, txs_at: dict[int, list] | None = None) -> Ledger:
    ledger = Ledger(G)
    for h in range(1, n + 1):
        produce(ledger, txs=(txs_at or {}).get(h, []))
    return ledger


# -- happy path -------------------------------------------------------------------------------


def test_build_and_import_in_turn_chain() -> None:
    ledger = chain(5, {1: [tx(G, 0, 0)], 3: [tx(G, 0, 1), tx(G, 1, 0)]})
    assert ledger.head.height == 5
    assert ledger.head.total_difficulty == 10
    assert ledger.state.next_nonce(0) == 2 and ledger.state.next_nonce(1) == 1
    assert len(ledger.state.contract.records) == 3
    assert ledger.state.proposal_txs[0][1] == 1
    assert ledger.mempool_transactions() == ()
    follower = Ledger(G)
    for h in range(1, 6):
        block = ledger.canonical_block(h)
        assert block is not None
        assert follower.import_block(block, FAR).status == "extended"
    assert follower.state.state_root() == ledger.state.state_root()
    assert follower.canonical_hashes() == ledger.canonical_hashes()


def test_genesis_block_is_height_zero() -> None:
    ledger = Ledger(G)
    assert ledger.canonical_block(0) == genesis_block(G)
    assert ledger.head.height == 0
    assert ledger.import_block(genesis_block(G), FAR).status == "known"


def test_known_block() -> None:
    ledger = chain(1)
    block = ledger.canonical_block(1)
    assert block is not None
    assert ledger.import_block(block, FAR).status == "known"


def test_contract_refusal_is_included_not_rejected() -> None:
    ledger = Ledger(G)
    t0 = tx(G, 0, 0, receiver=1)
    dup = tx(G, 0, 1, receiver=1, kf=1 - 10)  # same edge as t0, next nonce -> replay refusal
    assert t0.proposal().edge_key == dup.proposal().edge_key
    produce(ledger, txs=[t0, dup])
    records = ledger.state.contract.records
    assert [r.status for r in records] == [Status.PENDING, Status.REFUSED]
    assert records[1].reason is not None


# -- invalid blocks -----------------------------------------------------------------------------


def _base() -> tuple[Ledger, Block]:
    """A ledger at height 1 and a valid height-2 block (in turn, robot 2) not yet imported."""
    ledger = chain(1)
    block = produce(ledger, txs=[tx(G, 0, 0)], import_it=False)
    return ledger, block


def _reason(ledger: Ledger, block: Block, now: int = FAR) -> str | None:
    res = ledger.import_block(block, now)
    assert res.status == "invalid", res
    return res.reason


def test_valid_base_block_imports() -> None:
    ledger, block = _base()
    assert ledger.import_block(block, FAR).status == "extended"


def test_forged_signature() -> None:
    ledger, block = _base()
    sig = bytearray(block.header.signature)
    sig[0] ^= 1
    bad = Block(dataclasses.replace(block.header, signature=bytes(sig)), block.transactions)
    assert _reason(ledger, bad) == "bad_signature"
    assert ledger.rejected_blocks["bad_signature"] == 1


def test_wrong_signer_key() -> None:
    ledger, block = _base()
    assert _reason(ledger, forge(block, 3)) == "bad_signature"  # claims robot 2, key of 3


def test_unknown_signer() -> None:
    ledger, block = _base()
    assert _reason(ledger, forge(block, 9, signer=9)) == "unknown_signer"


def test_wrong_difficulty() -> None:
    ledger, block = _base()
    assert _reason(ledger, forge(block, 2, difficulty=1)) == "wrong_difficulty"
    assert _reason(ledger, forge(block, 3, signer=3, difficulty=2)) == "wrong_difficulty"


def test_bad_tx_root() -> None:
    ledger, block = _base()
    assert _reason(ledger, forge(block, 2, tx_root=bytes(32))) == "bad_tx_root"


def test_bad_state_root() -> None:
    ledger, block = _base()
    assert _reason(ledger, forge(block, 2, state_root=bytes(32))) == "bad_state_root"


def test_wrong_chain() -> None:
    ledger, block = _base()
    assert _reason(ledger, forge(block, 2, chain_id=bytes(32))) == "wrong_chain"


def test_bad_height() -> None:
    ledger, block = _base()
    assert _reason(ledger, forge(block, 2, height=6)) == "bad_height"  # 6 % 4 == 2: in turn


def test_signer_limit() -> None:
    # N=4, limit 3: robot 1 signed height 1, so it may not sign heights 2 or 3
    ledger = chain(1)
    assert not ledger.can_sign(1)
    assert ledger.build_block(1, seed(1), FAR) is None
    _, block = _base()
    bad = forge(block, 1, signer=1, difficulty=1)
    assert _reason(ledger, bad) == "signer_limit"
    assert ledger.can_sign(0) and ledger.can_sign(2) and ledger.can_sign(3)


def test_signer_limit_one_means_no_limit() -> None:
    g = genesis4(signer_limit=1)
    ledger = Ledger(g)
    for _ in range(3):
        produce(ledger, signer=1)
    assert ledger.head.height == 3


def test_timestamp_rules() -> None:
    ledger, block = _base()
    parent_ts = ledger.head.timestamp_ms
    early = forge(block, 2, timestamp_ms=parent_ts + P - 1)
    assert _reason(ledger, early) == "timestamp"
    future = forge(block, 2, timestamp_ms=parent_ts + P + 10_000)
    now = parent_ts + P + 10_000 - G.max_future_drift_ms - 1
    assert _reason(ledger, future, now) == "timestamp"
    assert ledger.import_block(future, now + 1).status == "extended"


def test_build_refuses_early_timestamp() -> None:
    ledger = chain(1)
    assert ledger.build_block(2, seed(2), ledger.head.timestamp_ms + P - 1) is None
    with pytest.raises(NodeError):
        ledger.build_block(2, seed(3), ledger.head.timestamp_ms + P)


def test_replayed_transaction_in_block() -> None:
    t = tx(G, 0, 0)
    ledger = chain(1, {1: [t]})
    block = produce(ledger, import_it=False)
    replay = with_txs(block, [t], 2)
    assert _reason(ledger, replay) == "bad_tx"
    assert ledger.add_transaction(t) == "replay"
    assert ledger.rejected_txs["replay"] == 1


def test_nonce_gap_in_block() -> None:
    ledger = chain(1)
    block = produce(ledger, import_it=False)
    assert _reason(ledger, with_txs(block, [tx(G, 0, 1)], 2)) == "bad_tx"


def test_too_many_transactions() -> None:
    g = genesis4(max_block_txs=1)
    ledger = Ledger(g)
    block = produce(ledger, txs=[tx(g, 0, 0), tx(g, 1, 0)], import_it=False)
    assert len(block.transactions) == 1
    bad = with_txs(block, [tx(g, 0, 0), tx(g, 1, 0)], 1)
    assert _reason(ledger, bad) == "too_large"


# -- mempool ------------------------------------------------------------------------------------


def test_mempool_admission() -> None:
    ledger = Ledger(G, max_mempool=2)
    t = tx(G, 0, 0)
    assert ledger.add_transaction(t) == "accepted"
    assert ledger.add_transaction(t) == "duplicate"
    same_id = type(t)(t.kind, t.chain_id, t.sender, t.nonce, t.payload, bytes(64))
    assert same_id.tx_id == t.tx_id and ledger.add_transaction(same_id) == "duplicate"
    u = tx(G, 2, 0)
    forged = type(u)(u.kind, u.chain_id, u.sender, u.nonce, u.payload, bytes(64))
    assert ledger.add_transaction(forged) == "bad_signature"
    stranger = tx(genesis4(signer_limit=1), 0, 0)  # another chain id
    assert ledger.add_transaction(stranger) == "wrong_chain"
    sybil = crypto.dev_key(9)
    bad_sender = make_proposal_tx(G, sybil, 9, 0, proposal(9, 1))
    assert ledger.add_transaction(bad_sender) == "unknown_sender"
    mismatch = make_proposal_tx(G, seed(0), 0, 1, proposal(1, 2))
    assert ledger.add_transaction(mismatch) == "sender_mismatch"
    assert ledger.add_transaction(tx(G, 1, 0)) == "accepted"
    assert ledger.add_transaction(tx(G, 2, 0)) == "mempool_full"
    assert ledger.add_transaction(tx(G, 3, 500)) == "nonce_too_far"


def test_mempool_future_nonces_are_packed_in_order() -> None:
    ledger = Ledger(G)
    for n in (2, 0, 1):
        assert ledger.add_transaction(tx(G, 0, n)) == "accepted"
    block = produce(ledger)
    assert [t.nonce for t in block.transactions] == [0, 1, 2]


# -- forks, reorgs, equivocation --------------------------------------------------------------


def _fork() -> tuple[Block, Block, Block, Block, object]:
    """Prefix block 1; branch X: robot 3 out of turn at height 2 with tx T;
    branch Y: robot 2 then robot 3 in turn (heavier). Returns (b1, x2, y2, y3, T)."""
    t = tx(G, 0, 0)
    base = chain(1)
    b1 = base.canonical_block(1)
    assert b1 is not None
    lx = Ledger(G)
    lx.import_block(b1, FAR)
    x2 = produce(lx, signer=3, txs=[t], ts=b1.header.timestamp_ms + P + 2 * 1000)
    ly = Ledger(G)
    ly.import_block(b1, FAR)
    y2 = produce(ly, signer=2)
    y3 = produce(ly, signer=3)
    return b1, x2, y2, y3, t


def test_reorg_returns_orphaned_tx_to_mempool() -> None:
    b1, x2, y2, y3, t = _fork()
    ledger = Ledger(G)
    assert ledger.import_block(b1, FAR).status == "extended"
    assert ledger.import_block(x2, FAR).status == "extended"
    assert ledger.state.next_nonce(0) == 1
    res = ledger.import_block(y2, FAR)
    assert res.status == "reorg" and res.depth == 1
    assert res.orphaned_tx_ids == (t.tx_id,) and res.requeued == 1  # type: ignore[attr-defined]
    assert ledger.in_mempool(t.tx_id)  # type: ignore[attr-defined]
    assert ledger.state.next_nonce(0) == 0
    assert ledger.import_block(y3, FAR).status == "extended"
    assert ledger.head.hash == y3.hash
    # the orphaned tx is included again by the next producer
    b4 = produce(ledger)
    assert t in b4.transactions


def test_reorg_same_tx_in_both_branches_is_reincluded() -> None:
    t = tx(G, 0, 0)
    base = chain(1)
    b1 = base.canonical_block(1)
    assert b1 is not None
    lx, ly = Ledger(G), Ledger(G)
    lx.import_block(b1, FAR)
    ly.import_block(b1, FAR)
    x2 = produce(lx, signer=3, txs=[t])
    y2 = produce(ly, signer=2, txs=[t])
    res = lx.import_block(y2, FAR)
    assert res.status == "reorg" and res.reincluded == 1 and res.orphaned_tx_ids == ()
    assert not lx.in_mempool(t.tx_id)
    assert x2.hash in {lx.block(x2.hash).hash}  # type: ignore[union-attr]


def test_any_import_order_gives_same_head_and_state() -> None:
    b1, x2, y2, y3, _ = _fork()
    blocks = [b1, x2, y2, y3]
    reference: tuple[bytes, bytes] | None = None
    for order in itertools.permutations(blocks):
        ledger = Ledger(G)
        for b in order:
            ledger.import_block(b, FAR)
        key = (ledger.head.hash, ledger.state.state_root())
        assert ledger.orphan_count == 0
        reference = reference or key
        assert key == reference
    assert reference is not None and reference[0] == y3.hash


def test_side_branch_and_orphans() -> None:
    b1, x2, y2, y3, _ = _fork()
    ledger = Ledger(G)
    ledger.import_block(b1, FAR)
    assert ledger.import_block(y3, FAR).status == "orphan"
    assert ledger.import_block(y3, FAR).status == "orphan"
    assert ledger.orphan_count == 1
    res = ledger.import_block(y2, FAR)
    assert res.status == "extended" and [r.status for r in res.connected] == ["extended"]
    assert ledger.import_block(x2, FAR).status == "side"
    assert ledger.head.hash == y3.hash and ledger.block(x2.hash) is not None


def test_orphan_pool_is_bounded() -> None:
    _, _, y2, y3, _ = _fork()
    ledger = Ledger(G, max_orphans=1)
    assert ledger.import_block(y2, FAR).status == "orphan"
    res = ledger.import_block(y3, FAR)
    assert res.status == "orphan" and res.reason == "orphan_pool_full"


def test_equal_weight_tie_break_lower_hash() -> None:
    base = chain(1)
    b1 = base.canonical_block(1)
    assert b1 is not None
    la, lb = Ledger(G), Ledger(G)
    la.import_block(b1, FAR)
    lb.import_block(b1, FAR)
    a2 = produce(la, signer=0)  # both out of turn at height 2: difficulty 1
    c2 = produce(lb, signer=3)
    low = min(a2.hash, c2.hash)
    for first, second in ((a2, c2), (c2, a2)):
        ledger = Ledger(G)
        ledger.import_block(b1, FAR)
        ledger.import_block(first, FAR)
        ledger.import_block(second, FAR)
        assert ledger.head.hash == low


def test_equivocation_evidence() -> None:
    ledger = chain(1)
    a = produce(ledger, import_it=False)
    b = produce(ledger, ts=a.header.timestamp_ms + 1, import_it=False)
    assert a.hash != b.hash and a.header.signer == b.header.signer
    ledger.import_block(a, FAR)
    ledger.import_block(b, FAR)
    assert len(ledger.equivocations) == 1
    ev = ledger.equivocations[0]
    assert (ev.height, ev.signer) == (2, 2) and {ev.hash_a, ev.hash_b} == {a.hash, b.hash}
    assert ledger.block(a.hash) and ledger.block(b.hash)
    assert ledger.head.hash == min(a.hash, b.hash)


def test_state_cache_eviction_re_executes() -> None:
    txs = {h: [tx(G, h % 4, h // 4)] for h in range(1, 9)}
    long = chain(8, txs)
    ledger = Ledger(G, state_cache_size=1)
    for h in range(1, 9):
        ledger.import_block(long.canonical_block(h), FAR)  # type: ignore[arg-type]
    mid = ledger.canonical_block(4)
    assert mid is not None
    st = ledger.state_at(mid.hash)
    assert st is not None and st.state_root() == mid.header.state_root
    # a side block on an old ancestor needs the re-executed state
    side = Ledger(G)
    for h in range(1, 4):
        side.import_block(long.canonical_block(h), FAR)  # type: ignore[arg-type]
    s4 = produce(side, signer=0, ts=side.head.timestamp_ms + P + 7)
    assert ledger.import_block(s4, FAR).status == "side"


# -- sync helpers ----------------------------------------------------------------------------


def test_locator_and_blocks_after() -> None:
    ledger = chain(20)
    hashes = ledger.canonical_hashes()
    loc = ledger.locator()
    assert loc == tuple(hashes[h] for h in (20, 19, 18, 16, 12, 4, 0))
    peer = chain(0)
    for h in range(1, 11):
        peer.import_block(ledger.canonical_block(h), FAR)  # type: ignore[arg-type]
    reply = ledger.blocks_after_locator(peer.locator(), limit=5)
    assert [b.height for b in reply] == [11, 12, 13, 14, 15]
    assert [b.height for b in ledger.blocks_after_locator([b"x" * 32], 3)] == [1, 2, 3]
    assert Ledger(G).locator() == (Ledger(G).genesis_block_hash,)


def test_next_block_time_wiggle() -> None:
    ledger = chain(1)
    ts = ledger.head.timestamp_ms
    assert ledger.next_block_time_ms(2) == ts + P  # in turn
    assert ledger.next_block_time_ms(3) == ts + P + 1000  # rank 1
    assert ledger.next_block_time_ms(0) == ts + P + 2000  # rank 2
    assert ledger.next_block_time_ms(1) is None  # signer limit
    assert consensus.wiggle_rank(G, 2, 1) == 3


def test_side_block_above_the_head_is_not_canonical() -> None:
    """Regression: a side-branch block higher than the head made ``is_canonical`` raise."""
    g = genesis4()
    main = Ledger(g)
    for signer in (1, 2, 3):  # in turn: total difficulty 6 at height 3
        produce(main, signer)
    side = Ledger(g)
    side_blocks = [produce(side, signer) for signer in (0, 3, 1, 0)]  # difficulty 5, height 4
    for block in side_blocks:
        assert main.import_block(block, FAR).status == "side"
    assert main.head.height == 3
    assert not main.is_canonical(side_blocks[-1].hash)
    # The side branch shares only genesis: a sync reply sends our three canonical blocks.
    assert [b.height for b in main.blocks_after_locator(side.locator())] == [1, 2, 3]
