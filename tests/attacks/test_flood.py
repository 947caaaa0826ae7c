"""``flood``: a valid key floods transactions, bad and twin blocks and chunks (issue 12).

Honest nodes stay on one growing chain, hold bounded mempools and pose graphs, put the twins'
evidence on chain, and still validate an honest triangle.
"""

from __future__ import annotations

from attack_harness import Swarm

from contracts import Status

FLOODER = 3


def test_a_flood_is_bounded_and_the_chain_keeps_growing() -> None:
    swarm = Swarm(4, {FLOODER: "flood:4"})
    swarm.world.around((0.0, 0.0), range(4), keyframe=10)
    for step in range(3):  # an honest triangle while the flood runs
        swarm.advance(10.0)
        tail, head = (0, 1, 2)[step], (1, 2, 0)[step]
        swarm.measure("plaza", (tail, 10), (head, 10))
    swarm.advance(40.0)
    flooder = swarm.nodes[FLOODER]
    assert flooder.counters["attack:flood_messages"] > 1000
    assert len(swarm.honest_heads()) == 1
    honest = [r for r in swarm.records() if r.proposal.sender != FLOODER]
    assert len(honest) == 3 and all(r.status is Status.VALIDATED for r in honest)
    for node in swarm.honest.values():
        ledger = node.ledger
        assert ledger.head.height >= 10
        held = [t for t in ledger.mempool_transactions() if t.sender == FLOODER]
        assert len(held) <= ledger.max_per_sender
        assert node.counters["dropped:posegraph:too_far"] > 0
        assert node.counters["dropped:block:bad_state_root"] > 0
        assert node.pose_graph.num_pending(FLOODER) == 0
        side = ledger.block_count - (ledger.head.height + 1)
        assert side <= ledger.max_twins * (ledger.head.height + 1)
        assert FLOODER in {signer for signer, _ in ledger.state.equivocators}
