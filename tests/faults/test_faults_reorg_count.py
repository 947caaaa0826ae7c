"""Reorg counters, which the summary's ``faults`` section uses to tell a reorg from a lost
validated loop closure, see every head change to another branch."""

from node import consensus, crypto
from node.keys import Keys
from node.ledger import Ledger
from node.mapping.pgo import optimise
from node.runtime import NodeConfig, NodeRuntime
from tests.node.node_scenarios import genesis4, produce


def test_a_reorg_through_connected_orphans_is_counted():
    """A heavier branch whose tip arrives before its base: the base is a side block, the tip it
    connects moves the head. Before, only the base's own outcome was looked at."""
    g = genesis4()
    first, second = consensus.inturn_signer(g, 1), consensus.inturn_signer(g, 2)
    other = next(r for r in g.authority_ids if r not in (first, second))
    ours, theirs = Ledger(g), Ledger(g)
    a1 = produce(ours, signer=first)  # in turn: difficulty 2
    b1 = produce(theirs, signer=other)  # out of turn: difficulty 1
    b2 = produce(theirs, signer=second)  # in turn: the branch weighs 3
    receiver = NodeRuntime(
        NodeConfig(robot=other, pgo_interval_s=1e9, proximity_filter=False),
        g,
        crypto.dev_key(other),
        optimiser=optimise,
    )
    receiver.now = 1e6  # every block is in the past
    keys = Keys(g.swarm)
    for block in (a1, b2, b1):
        receiver.handle(keys.robot(first, "block"), block.encode())
    assert receiver.ledger.head.hash == b2.hash
    assert receiver.counters["reorgs"] == 1 and receiver.counters["reorg_depth_max"] == 1
