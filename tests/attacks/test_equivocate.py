"""``equivocate``: two signed blocks at one height; detected, one kept, evidence recorded."""

from __future__ import annotations

from pathlib import Path

from attack_harness import Swarm

from contracts import ContractParams
from node.block import EMPTY_ROOT
from node.store import BlockStore

EQUIVOCATOR = 1


def test_equivocation_is_detected_one_block_kept_and_evidence_recorded() -> None:
    # Which twin wins is a hash tie-break, so the scenario depends on the genesis hash: a
    # contract parameter this scenario never uses (no odometry here) picks one where an empty
    # twin beats a block with proposals.
    salt = ContractParams(max_cycle_candidates=9)
    swarm = Swarm(4, {EQUIVOCATOR: "equivocate"}, contract_params=salt)
    for i, (tail, head) in enumerate(((0, 1), (1, 2), (2, 0), (3, 0), (0, 2), (2, 3))):
        swarm.world.around((0.0, 0.0), range(4), keyframe=10 + i)
        swarm.advance(7.5)  # a schedule where an empty twin wins twice (hash tie-break)
        swarm.measure("plaza", (tail, 10 + i), (head, 10 + i))
    swarm.advance(60.0)
    twins = swarm.nodes[EQUIVOCATOR].counters["attack:equivocations"]
    assert twins >= 3
    for node in swarm.honest.values():
        ledger = node.ledger
        evidence = ledger.equivocations
        assert len(evidence) == twins
        assert {e.signer for e in evidence} == {EQUIVOCATOR}
        for e in evidence:
            a, b = ledger.block(e.hash_a), ledger.block(e.hash_b)
            assert a is not None and b is not None  # both signed blocks kept as evidence
            assert a.height == b.height == e.height and a.header.signer == b.header.signer
            assert EMPTY_ROOT in (a.header.tx_root, b.header.tx_root)
            assert ledger.is_canonical(e.hash_a) != ledger.is_canonical(e.hash_b)  # one kept
        assert node.status_json(full=False)["equivocations"] == twins
    assert len(swarm.honest_heads()) == 1
    # where the empty twin won, the loser's transactions went back to the mempool and made it
    # into a later block: all six proposals are on chain
    ledger = swarm.observer().ledger
    lost = [
        e
        for e in ledger.equivocations
        for kept, lost in ((e.hash_a, e.hash_b), (e.hash_b, e.hash_a))
        if ledger.is_canonical(kept) and ledger.block(lost).transactions  # type: ignore[union-attr]
    ]
    assert lost, "the scenario has a height where the empty twin beat a block with proposals"
    assert len(swarm.records()) == 6
    assert all(n.ledger.mempool_transactions() == () for n in swarm.honest.values())


def test_the_evidence_survives_a_restart(tmp_path: Path) -> None:
    """Both signed blocks are stored, so a node rebuilt from disk finds the evidence again."""
    swarm = Swarm(4, {EQUIVOCATOR: "equivocate"})
    swarm.advance(30.0)
    ledger = swarm.observer().ledger
    with BlockStore(tmp_path / "ledger.sqlite", swarm.genesis) as store:
        for block_hash in ledger._nodes:  # every block of the tree, side branches included
            block = ledger.block(block_hash)
            if block is not None and block.height > 0:
                store.put_block(block)
        rebuilt = store.load_ledger()
    assert rebuilt.equivocations == ledger.equivocations != []
    assert rebuilt.head.hash == ledger.head.hash


def test_the_evidence_goes_on_chain_and_the_equivocator_pays() -> None:
    """Issue 12: equivocations were recorded locally and cost the equivocator nothing."""
    swarm = Swarm(4, {EQUIVOCATOR: "equivocate"})
    swarm.advance(60.0)
    for node in swarm.honest.values():
        state = node.ledger.state
        proven = {signer for signer, _ in state.equivocators}
        assert proven == {EQUIVOCATOR}
        assert state.contract.balances[EQUIVOCATOR] < state.contract.balances[0]
        assert state.contract.reputation[EQUIVOCATOR] == 0
    roots = {node.ledger.state.state_root() for node in swarm.honest.values()}
    heads = swarm.honest_heads()
    assert len(heads) == 1 and len(roots) == 1
    reported = sum(n.counters["evidence_reported"] for n in swarm.honest.values())
    assert reported >= len(swarm.observer().ledger.state.equivocators)
