"""``spam``: proposes as fast as it can until broke; honest traffic keeps flowing."""

from __future__ import annotations

from attack_harness import Swarm

from contracts import ContractParams, RefusalReason, Status

SPAMMER = 3


def spam_run(balance: int, seconds: float = 90.0) -> Swarm:
    params = ContractParams(initial_balance=balance)
    swarm = Swarm(4, {SPAMMER: "spam"}, contract_params=params)
    swarm.world.around((0.0, 0.0), range(4), keyframe=10)
    for step in range(3):  # an honest triangle while the spam runs
        swarm.advance(10.0)
        tail, head = (0, 1, 2)[step], (1, 2, 0)[step]
        swarm.measure("plaza", (tail, 10), (head, 10))
    swarm.advance(seconds)
    return swarm


def test_spam_ends_when_broke() -> None:
    swarm = spam_run(balance=100)
    spam = [r for r in swarm.records(SPAMMER) if r.proposal.scene.startswith("spam-")]
    assert len(spam) == 100  # exactly initial_balance / stake proposals made it on chain
    assert all(r.status is Status.PENDING for r in spam)  # a fabricated edge closes nothing
    assert not any(r.reason is RefusalReason.INSUFFICIENT_BALANCE for r in spam)
    contract = swarm.observer().ledger.state.contract
    assert contract.balances[SPAMMER] == 0
    spammer = swarm.nodes[SPAMMER]
    assert spammer.counters["attack:spam_broke"] == 1
    assert spammer.counters["attack:spam_proposals"] == 100
    nonce = swarm.observer().ledger.state.next_nonce(SPAMMER)
    swarm.advance(30.0)
    assert swarm.observer().ledger.state.next_nonce(SPAMMER) == nonce  # silence once broke
    assert len(swarm.honest_heads()) == 1


def test_honest_loop_closures_still_get_through() -> None:
    swarm = spam_run(balance=100)
    honest = [r for r in swarm.records() if r.proposal.sender != SPAMMER]
    assert len(honest) == 3 and all(r.status is Status.VALIDATED for r in honest)
    for node in swarm.honest.values():
        assert node.ledger.mempool_transactions() == ()
        for height in range(1, node.ledger.head.height + 1):
            block = node.ledger.canonical_block(height)
            assert block is not None and len(block.transactions) <= swarm.genesis.max_block_txs


def test_spam_is_paced_by_the_nonce_window() -> None:
    swarm = Swarm(4, {SPAMMER: "spam:256"})
    swarm.advance(1.0)  # before any block: at most max_nonce_ahead + 1 in flight
    pending = swarm.observer().ledger.mempool_transactions()
    assert len(pending) == swarm.observer().ledger.max_nonce_ahead + 1
    assert swarm.drops(SPAMMER, "own_tx:nonce_too_far") == 0
