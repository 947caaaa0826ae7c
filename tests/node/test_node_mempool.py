"""Mempool bounds against a Byzantine robot with a valid key (issue 12, item 3).

One sender must not be able to push an honest transaction out: (sender, nonce) is one slot,
each sender has a quota, a full mempool evicts from the largest sender first, and transactions
at gap nonces (never includable) expire.
"""

from __future__ import annotations

from node_scenarios import genesis4, produce, seed, tx

from contracts import LoopClosureProposal
from node import crypto
from node.ledger import Ledger
from node.transaction import Transaction, make_proposal_tx

G = genesis4()
BYZ = 3


def flood_tx(nonce: int, variant: int) -> Transaction:
    """Robot 3's transaction at ``nonce``; ``variant`` changes the payload (a new tx id)."""
    proposal = LoopClosureProposal(f"flood-{variant}", BYZ, 1, 0, 2, (1.0, 0.0, 0.0))
    return make_proposal_tx(G, seed(BYZ), BYZ, nonce, proposal)


def test_one_slot_per_sender_and_nonce() -> None:
    """4,096 transactions at one gap nonce made an honest one ``mempool_full`` on old main."""
    ledger = Ledger(G)
    verdicts = [ledger.add_transaction(flood_tx(1, v)) for v in range(4096)]
    assert verdicts[0] == "accepted"
    assert set(verdicts[1:]) == {"nonce_taken"}
    assert ledger.rejected_txs["nonce_taken"] == 4095
    assert len(ledger.mempool_transactions()) == 1
    assert ledger.add_transaction(tx(G, 0, 0)) == "accepted"


def test_per_sender_quota() -> None:
    ledger = Ledger(G, max_per_sender=4)
    assert [ledger.add_transaction(flood_tx(n, 0)) for n in range(6)] == (
        ["accepted"] * 4 + ["sender_quota"] * 2
    )
    assert ledger.add_transaction(tx(G, 0, 0)) == "accepted"
    assert sum(1 for t in ledger.mempool_transactions() if t.sender == BYZ) == 4


def test_full_mempool_evicts_from_the_largest_sender() -> None:
    ledger = Ledger(G, max_mempool=8)
    for n in range(8):
        assert ledger.add_transaction(flood_tx(n, 0)) == "accepted"
    honest = [tx(G, 0, 0), tx(G, 1, 0), tx(G, 2, 0)]
    assert [ledger.add_transaction(t) for t in honest] == ["accepted"] * 3
    held = ledger.mempool_transactions()
    assert len(held) == 8
    assert sorted(t.nonce for t in held if t.sender == BYZ) == [0, 1, 2, 3, 4]  # top evicted
    assert ledger.evicted_txs == 3
    # A sender that already holds its fair share gets no eviction of its peers.
    for n in range(1, 3):
        assert ledger.add_transaction(tx(G, 0, n)) == "accepted"  # evicts robot 3's 4, 3
    assert ledger.add_transaction(tx(G, 0, 3)) == "mempool_full"  # 3 vs 3: no churn


def test_gap_nonces_expire() -> None:
    ledger = Ledger(G, max_gap_age_blocks=4)
    gap = flood_tx(5, 0)  # robot 3's next nonce is 0: never includable
    assert ledger.add_transaction(gap) == "accepted"
    queued = tx(G, 1, 1)  # waits for nonce 0, which comes in block 2
    assert ledger.add_transaction(queued) == "accepted"
    produce(ledger)
    produce(ledger, txs=[tx(G, 1, 0)])
    assert ledger.in_mempool(gap.tx_id)
    for _ in range(3):
        produce(ledger, txs=[])
    assert not ledger.in_mempool(gap.tx_id)
    assert ledger.expired_txs == 1
    # the once-gapped transaction of robot 1 was included, not expired
    assert ledger.state.next_nonce(1) == 2


def test_a_filled_gap_is_included_before_it_expires() -> None:
    ledger = Ledger(G, max_gap_age_blocks=2)
    for n in (1, 2):
        assert ledger.add_transaction(flood_tx(n, 0)) == "accepted"
    produce(ledger)
    assert ledger.state.next_nonce(BYZ) == 0
    produce(ledger, txs=[flood_tx(0, 0)])
    assert ledger.state.next_nonce(BYZ) == 3
    assert ledger.expired_txs == 0


def test_a_flood_at_taken_nonces_costs_no_signature_check() -> None:
    """Refusals by nonce come before the signature: they neither cost a verification nor
    fill the bounded cache of verified signatures with the flood's messages."""
    ledger = Ledger(G)
    assert ledger.add_transaction(flood_tx(1, 0)) == "accepted"
    flood = [flood_tx(1, v) for v in range(1, 200)]
    before = crypto._verify_exact.cache_info()
    assert {ledger.add_transaction(t) for t in flood} == {"nonce_taken"}
    after = crypto._verify_exact.cache_info()
    assert (after.hits, after.misses) == (before.hits, before.misses)


def test_long_messages_are_verified_without_memo() -> None:
    message = bytes(range(256)) * 16  # a pose-graph chunk's size class
    signature = crypto.sign(seed(0), message)
    before = crypto._verify_exact.cache_info().currsize
    assert crypto.verify(crypto.public_key(seed(0)), message, signature)
    assert crypto._verify_exact.cache_info().currsize == before
