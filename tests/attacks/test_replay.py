"""``replay``: old transactions re-sent and an old proposal re-signed; both refused."""

from __future__ import annotations

from attack_harness import Swarm

from contracts import RefusalReason, Status

REPLAYER = 3


def test_replayed_transactions_and_proposals_are_refused() -> None:
    swarm = Swarm(4, {REPLAYER: "replay:8"})
    swarm.world.around((0.0, 0.0), range(4), keyframe=10)
    for tail, head in ((0, 1), (1, 2), (2, 0), (REPLAYER, 0)):
        swarm.measure("plaza", (tail, 10), (head, 10))
    swarm.advance(20.0)  # the first proposals are on chain
    balance = swarm.observer().ledger.state.contract.balances[REPLAYER]
    swarm.world.around((0.0, 0.0), range(4), keyframe=20)
    swarm.measure("plaza", (REPLAYER, 20), (1, 20))  # triggers the replay
    swarm.advance(20.0)
    replayed = swarm.nodes[REPLAYER].counters["attack:replayed_txs"]
    assert replayed == 4  # every transaction on chain then
    for robot, node in swarm.honest.items():
        assert swarm.drops(robot, "tx:replay") == replayed
        assert node.ledger.rejected_txs.get("replay") == replayed
    again = [r for r in swarm.records(REPLAYER) if r.status is Status.REFUSED]
    assert [r.reason for r in again] == [RefusalReason.REPLAY]
    (first,) = [r for r in swarm.records(REPLAYER) if r.status is not Status.REFUSED][:1]
    assert again[0].proposal == first.proposal and again[0].index > first.index
    # the refused replay took no stake: only the new proposal's stake left the balance
    assert swarm.observer().ledger.state.contract.balances[REPLAYER] == balance - 1
    assert len(swarm.honest_heads()) == 1
