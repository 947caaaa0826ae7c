"""Scenario builders for the node tests: named fixed dev keys, proposals, blocks, forgeries."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from contracts import LoopClosureProposal
from node import consensus, crypto
from node.block import Block, BlockHeader
from node.genesis import Genesis, make_dev_genesis
from node.ledger import Ledger
from node.transaction import Transaction, make_proposal_tx

FAR = 2**62
"""A ``now_ms`` far in the future (no drift rejection)."""


def genesis4(**overrides: object) -> Genesis:
    """4 robots (0..3), dev keys, default signer limit 3."""
    return make_dev_genesis(4, swarm="test", **overrides)  # type: ignore[arg-type]


def seed(robot: int) -> bytes:
    """Named fixed test key of ``robot``."""
    return crypto.dev_key(robot)


def proposal(
    sender: int, receiver: int, scene: str = "s0", kf: int = 1, t: tuple = (1.0, 0.0, 0.0)
) -> LoopClosureProposal:
    return LoopClosureProposal(scene, sender, kf, receiver, kf + 1, t)


def tx(
    g: Genesis, sender: int, nonce: int, receiver: int | None = None, kf: int = 1
) -> Transaction:
    rcv = (sender + 1) % g.n if receiver is None else receiver
    return make_proposal_tx(
        g, seed(sender), sender, nonce, proposal(sender, rcv, kf=kf + nonce * 10)
    )


def produce(
    ledger: Ledger,
    signer: int | None = None,
    txs: Sequence[Transaction] = (),
    ts: int | None = None,
    import_it: bool = True,
) -> Block:
    """Add ``txs``, build a block by ``signer`` (default: in-turn) and import it."""
    for t in txs:
        ledger.add_transaction(t)
    height = ledger.head.height + 1
    who = consensus.inturn_signer(ledger.genesis, height) if signer is None else signer
    when = ts if ts is not None else ledger.head.timestamp_ms + ledger.genesis.block_period_ms
    block = ledger.build_block(who, seed(who), when)
    assert block is not None, f"robot {who} may not sign height {height}"
    if import_it:
        res = ledger.import_block(block, FAR)
        assert res.accepted, res
    return block


def forge(block: Block, key_robot: int, **changes: object) -> Block:
    """``block`` with header fields changed and re-signed by ``key_robot``'s key."""
    header = dataclasses.replace(block.header, **changes, signature=bytes(64))  # type: ignore[arg-type]
    return Block(header.signed(seed(key_robot)), block.transactions)


def with_txs(block: Block, txs: Sequence[Transaction], key_robot: int) -> Block:
    """Replace the transactions, fix the tx root and re-sign (state root left as is)."""
    from node.block import merkle_root

    header = dataclasses.replace(
        block.header, tx_root=merkle_root([t.tx_id for t in txs]), signature=bytes(64)
    )
    return Block(header.signed(seed(key_robot)), tuple(txs))


def header_of(block: Block) -> BlockHeader:
    return block.header
