"""Equivocation: caps on twin blocks, evidence on chain, a penalty (issue 12, item 3).

On old main one signer's 500 blocks on genesis were all accepted, 499 equivocations recorded,
and nothing happened to the equivocator.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from node_scenarios import FAR, forge, genesis4, produce, seed, tx

from node.block import Block
from node.errors import DecodeError
from node.evidence import (
    EQUIVOCATION_PENALTY,
    EquivocationEvidence,
    make_evidence_tx,
)
from node.ledger import Ledger
from node.store import BlockStore
from node.transaction import TxKind

G = genesis4()
BYZ = 1  # in turn at height 1


def twins(ledger: Ledger, count: int, signer: int = BYZ) -> list[Block]:
    """``count`` distinct blocks ``signer`` signs on the head (timestamps differ)."""
    first = produce(ledger, signer=signer, import_it=False)
    return [forge(first, signer, timestamp_ms=first.header.timestamp_ms + i) for i in range(count)]


def evidence_of(a: Block, b: Block) -> EquivocationEvidence:
    return EquivocationEvidence.of(a.header, b.header)


def test_twins_per_signer_and_parent_are_capped() -> None:
    ledger = Ledger(G)
    blocks = twins(Ledger(G), 500)
    results = [ledger.import_block(b, FAR) for b in blocks]
    assert sum(r.accepted for r in results) == 2  # the first and one twin: the evidence
    assert {r.reason for r in results[2:]} == {"equivocation_cap"}
    assert ledger.block_count == 3  # genesis and the two
    assert len(ledger.equivocations) == 1


def test_a_capped_twin_that_others_build_on_is_connected() -> None:
    """Liveness: an honest node whose head is the third twin is still followed."""
    blocks = twins(Ledger(G), 3)
    other = Ledger(G)
    assert other.import_block(blocks[2], FAR).status == "extended"
    child = produce(other, signer=2)
    ledger = Ledger(G)
    for b in blocks:
        ledger.import_block(b, FAR)
    assert ledger.block(blocks[2].hash) is None
    res = ledger.import_block(child, FAR)
    assert res.accepted, res
    assert ledger.head.hash == child.hash


def test_the_equivocations_held_are_capped() -> None:
    ledger = Ledger(G, max_equivocations=3)
    for signer in range(4):  # every robot may sign height 1 on genesis
        for b in twins(Ledger(G), 2, signer):
            ledger.import_block(b, FAR)
    assert len(ledger.equivocations) == 3
    assert ledger.equivocations_dropped == 1


def test_evidence_encoding_round_trips_and_is_ordered() -> None:
    a, b = twins(Ledger(G), 2)
    ev = evidence_of(b, a)
    assert ev == evidence_of(a, b)
    assert ev.header_a.hash < ev.header_b.hash
    assert EquivocationEvidence.decode(ev.encode()) == ev
    with pytest.raises(DecodeError):
        EquivocationEvidence.decode(ev.encode()[:-1])


def bad_evidence_cases() -> dict[str, EquivocationEvidence]:
    base = Ledger(G)
    a, b = twins(base, 2)
    other_parent = forge(b, BYZ, parent_hash=bytes(32))
    other_signer = twins(Ledger(G), 1, signer=2)[0]
    unsigned = Block(dataclasses.replace(b.header, signature=bytes(64)), ())
    other_chain = forge(b, BYZ, chain_id=bytes(32))
    other_height = forge(b, BYZ, height=5)
    return {
        "same block": EquivocationEvidence(a.header, a.header),
        "other parent": evidence_of(a, other_parent),
        "other signer": evidence_of(a, other_signer),
        "bad signature": evidence_of(a, unsigned),
        "other chain": evidence_of(a, other_chain),
        "other height": evidence_of(a, other_height),
        "unordered": EquivocationEvidence(
            *sorted((a.header, b.header), key=lambda h: h.hash)[::-1]
        ),
    }


@pytest.mark.parametrize("case", list(bad_evidence_cases()))
def test_bad_evidence_is_refused(case: str) -> None:
    ev = bad_evidence_cases()[case]
    t = make_evidence_tx(G, seed(0), 0, 0, ev)
    assert Ledger(G).add_transaction(t) == "bad_evidence"


def test_evidence_on_chain_penalises_the_equivocator_once() -> None:
    ledger = Ledger(G)
    a, b = twins(Ledger(G), 2)
    ledger.import_block(a, FAR)
    ledger.import_block(b, FAR)
    produce(ledger, txs=[tx(G, BYZ, 0)])  # the equivocator proposes: its balance is staked
    before = ledger.state.contract.balances[BYZ]
    ev = evidence_of(a, b)
    reports = [make_evidence_tx(G, seed(r), r, ledger.state.next_nonce(r), ev) for r in (0, 2)]
    assert reports[0].kind == TxKind.EQUIVOCATION_EVIDENCE
    produce(ledger, txs=reports)  # both reporters: the second is a no-op
    state = ledger.state
    assert state.equivocators == {(BYZ, 1)}
    assert state.contract.balances[BYZ] == before - EQUIVOCATION_PENALTY
    assert state.contract.reputation[BYZ] == 0
    assert state.next_nonce(0) == 1 and state.next_nonce(2) == 1
    follower = Ledger(G)
    for h in range(1, ledger.head.height + 1):
        block = ledger.canonical_block(h)
        assert block is not None
        assert follower.import_block(block, FAR).accepted
    assert follower.state.state_root() == ledger.state.state_root()


def test_a_broke_equivocator_keeps_a_balance_of_zero() -> None:
    g = genesis4()
    ledger = Ledger(g)
    a, b = twins(Ledger(g), 2)
    ledger.import_block(a, FAR)
    state = ledger.state.copy()
    state.contract.balances[BYZ] = 3
    ev = evidence_of(a, b)
    state.apply_transaction(make_evidence_tx(g, seed(0), 0, 0, ev), 2)
    assert state.contract.balances[BYZ] == 0


def test_a_store_holding_a_connected_third_twin_reloads(tmp_path: Path) -> None:
    """A live run stored a third twin an honest block built on; the restart refused it
    (``equivocation_cap`` at height 1) and the node could not start."""
    blocks = twins(Ledger(G), 3)
    other = Ledger(G)
    other.import_block(blocks[2], FAR)
    child = produce(other, signer=2)
    ledger = Ledger(G)
    for b in (*blocks, child):
        ledger.import_block(b, FAR)
    kept = [b for b in (*blocks, child) if ledger.block(b.hash) is not None]
    assert len(kept) == 4
    with BlockStore(tmp_path / "ledger.sqlite", G) as store:
        for b in kept:
            store.put_block(b)
        rebuilt = store.load_ledger()
    assert rebuilt.head.hash == ledger.head.hash == child.hash
    assert rebuilt.canonical_hashes() == ledger.canonical_hashes()
    # in hash order another twin may be the third: held, and without a child left out
    assert rebuilt.block_count >= ledger.block_count - 1
    assert rebuilt.reexec_budget == Ledger(G).reexec_budget
