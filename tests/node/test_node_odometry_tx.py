"""``COMMIT_ODOMETRY`` (TxKind 2): encoding, verification, execution into the contract."""

from __future__ import annotations

import pytest
from node_scenarios import FAR, genesis4, produce, seed

from contracts.odometry import OdometryCommitment
from node.errors import DecodeError, InvalidTransaction
from node.ledger import Ledger
from node.transaction import (
    MAX_ODOMETRY_ENTRIES,
    Transaction,
    TxKind,
    decode_odometry,
    encode_odometry,
    make_odometry_tx,
    verify_transaction,
)

COV = (4e-6, 0.0, 0.0, 0.0, 4e-6, 0.0, 0.0, 0.0, 2e-5)
STEP = ((0.5, 0.0, 0.01), COV)


def test_encoding_round_trips_and_rejects_garbage() -> None:
    c = OdometryCommitment(2, 1, (STEP, ((0.4, 0.1, -0.2), COV)))
    assert decode_odometry(encode_odometry(c)) == c
    data = encode_odometry(c)
    for bad in (data[:-1], data + b"\0", b"\x50" + data[1:]):
        with pytest.raises(DecodeError):
            decode_odometry(bad)
    with pytest.raises(ValueError):
        encode_odometry(OdometryCommitment(2, 1, (STEP,) * (MAX_ODOMETRY_ENTRIES + 1)))


def test_verification_binds_the_commitment_to_its_signer() -> None:
    g = genesis4()
    tx = make_odometry_tx(g, seed(1), 1, 0, OdometryCommitment(1, 1, (STEP,) * 32))
    assert tx.size <= g.max_tx_bytes
    verify_transaction(g, Transaction.decode(tx.encode()))
    forged = make_odometry_tx(g, seed(1), 1, 0, OdometryCommitment(2, 1, (STEP,)))
    with pytest.raises(InvalidTransaction, match="sender_mismatch"):
        verify_transaction(g, forged)
    garbage = Transaction(TxKind.COMMIT_ODOMETRY, g.genesis_hash, 1, 0, b"\x4f\x01").signed(seed(1))
    with pytest.raises(InvalidTransaction, match="bad_payload"):
        verify_transaction(g, garbage)


def test_blocks_execute_commitments_into_every_replica() -> None:
    g = genesis4()
    a, b = Ledger(g), Ledger(g)
    txs = [
        make_odometry_tx(g, seed(1), 1, 0, OdometryCommitment(1, 1, (STEP,) * 3)),
        make_odometry_tx(g, seed(1), 1, 1, OdometryCommitment(1, 9, (STEP,))),  # a gap
        make_odometry_tx(g, seed(1), 1, 2, OdometryCommitment(1, 4, (STEP,))),
    ]
    block = produce(a, txs=txs)
    assert b.import_block(block, FAR).accepted  # re-executed: the same state root
    for ledger in (a, b):
        log = ledger.state.contract.odometry[1]
        assert log.next_keyframe == 5  # the gap was refused, its nonce used
        assert ledger.state.next_nonce(1) == 3
    assert a.state.state_root() == b.state.state_root()
