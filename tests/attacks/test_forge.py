"""``forge``: blocks with a bad signature or a false (but signed) state root."""

from __future__ import annotations

from attack_harness import Swarm, canonical_signers

FORGER = 1


def test_forged_blocks_are_rejected_with_their_reason() -> None:
    swarm = Swarm(4, {FORGER: "forge"})
    swarm.world.around((0.0, 0.0), range(4), keyframe=10)
    swarm.measure("plaza", (0, 10), (1, 10))
    swarm.advance(80.0)
    forged = swarm.nodes[FORGER].counters["attack:forged_blocks"]
    assert forged >= 4
    for robot, node in swarm.honest.items():
        bad_signature = swarm.drops(robot, "block:bad_signature")
        bad_root = swarm.drops(robot, "block:bad_state_root")
        assert bad_signature == bad_root == forged // 2
        rejected = node.ledger.rejected_blocks
        assert rejected == {"bad_signature": bad_root, "bad_state_root": bad_root}
        assert FORGER not in canonical_signers(node)
    assert len(swarm.honest_heads()) == 1
    # the chain kept going: out-of-turn signers fill the forger's slots (a liveness cost of
    # about a quarter of the blocks with one forger in four: delays and the signer limit)
    assert swarm.observer().ledger.head.height >= 0.7 * 80.0 / swarm.genesis.block_period_s
    # the forger follows the honest chain, the proposal was included
    assert swarm.nodes[FORGER].ledger.head.hash == swarm.observer().ledger.head.hash
    assert len(swarm.records()) == 1
