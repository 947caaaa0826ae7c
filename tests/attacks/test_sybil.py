"""``sybil``: identities outside the genesis, and impersonation with a fake key."""

from __future__ import annotations

from attack_harness import Swarm

ATTACKER = 3


def test_sybil_transactions_are_dropped_and_counted() -> None:
    swarm = Swarm(4, {ATTACKER: "sybil:3"})
    swarm.world.around((0.0, 0.0), range(4), keyframe=10)
    swarm.measure("plaza", (ATTACKER, 10), (0, 10))
    swarm.measure("plaza", (ATTACKER, 10), (1, 10))
    swarm.advance(20.0)
    for robot, node in swarm.honest.items():
        assert swarm.drops(robot, "tx:unknown_sender") == 3 * 2
        assert swarm.drops(robot, "tx:bad_signature") == 2  # the impersonation of robot 0
        assert node.ledger.rejected_txs == {"unknown_sender": 6, "bad_signature": 2}
    senders = {r.proposal.sender for r in swarm.records()}
    assert senders == {ATTACKER}  # its own, genuine proposals are on chain, nothing else
    assert swarm.observer().ledger.state.next_nonce(0) == 0  # the impersonation left no trace
    assert swarm.nodes[ATTACKER].counters["attack:sybil_txs"] == 8
    assert len(swarm.honest_heads()) == 1


def test_sybil_identities_are_outside_the_genesis_and_distinct() -> None:
    swarm = Swarm(4, {2: "sybil:2", 3: "sybil:2"})
    swarm.world.around((0.0, 0.0), range(4), keyframe=10)
    swarm.measure("plaza", (2, 10), (0, 10))
    swarm.measure("plaza", (3, 10), (0, 10))
    ids = [swarm.nodes[r].proposer.attack_memory["sybil_ids"] for r in (2, 3)]
    assert len(set(ids[0]) | set(ids[1])) == 4
    assert not any(swarm.genesis.is_authority(r) for r in ids[0] + ids[1])
    assert swarm.drops(0, "tx:unknown_sender") == 4
