"""Clique-style proof-of-authority rules as pure functions of the genesis and ancestry.

- In-turn signer of height ``h`` is ``authorities[h % N]`` (sorted by robot id); it signs with
  difficulty 2, every other authority signs "out of turn" with difficulty 1.
- Signer limit ``L`` (genesis): a signer may sign at most one of any ``L`` consecutive blocks,
  i.e. it must not have signed any of the last ``L - 1`` blocks (``L = 1``: no limit). The
  genesis block (height 0) has no signer.
- Timing: the earliest timestamp of a block is ``parent + period`` for the in-turn signer and
  ``parent + period + out_of_turn_delay * rank`` for others, ``rank = (signer_index -
  inturn_index) mod N`` (a deterministic "wiggle" so out-of-turn signers rarely collide).
  Validation enforces only ``timestamp >= parent + period`` and ``timestamp <= now + drift``:
  the wiggle is a production schedule, not a validity rule (as in Clique).
- Fork choice: heaviest total difficulty wins; on a tie the lower block hash wins (bytes
  compared lexicographically), so every node picks the same head from the same block set.
"""

from __future__ import annotations

from collections.abc import Sequence

from node import crypto
from node.block import BLOCK_VERSION, BlockHeader
from node.errors import InvalidBlock
from node.genesis import Genesis

DIFF_IN_TURN = 2
DIFF_NO_TURN = 1


def inturn_signer(genesis: Genesis, height: int) -> int:
    """Robot id of the in-turn signer of ``height``."""
    return genesis.authorities[height % genesis.n][0]


def expected_difficulty(genesis: Genesis, height: int, signer: int) -> int:
    """2 when ``signer`` is in turn at ``height``, else 1."""
    return DIFF_IN_TURN if inturn_signer(genesis, height) == signer else DIFF_NO_TURN


def signer_allowed(genesis: Genesis, recent_signers: Sequence[int], signer: int) -> bool:
    """True when ``signer`` signed none of the last ``signer_limit - 1`` blocks.

    ``recent_signers`` lists the signers of the parent's ancestry, oldest first, newest last
    (genesis excluded); only its last ``signer_limit - 1`` entries matter.
    """
    window = genesis.signer_limit - 1
    if window <= 0:
        return True
    return signer not in tuple(recent_signers)[-window:]


def wiggle_rank(genesis: Genesis, height: int, signer: int) -> int:
    """``(signer_index - inturn_index) mod N``; 0 for the in-turn signer."""
    index = genesis.index_of(signer)
    if index is None:
        raise ValueError(f"robot {signer} is not an authority")
    return (index - height % genesis.n) % genesis.n


def earliest_timestamp_ms(genesis: Genesis, parent_ts: int, height: int, signer: int) -> int:
    """Earliest time at which ``signer`` should produce block ``height`` (ms)."""
    rank = wiggle_rank(genesis, height, signer)
    return parent_ts + genesis.block_period_ms + genesis.out_of_turn_delay_ms * rank


def timestamp_valid(genesis: Genesis, parent_ts: int, timestamp_ms: int, now_ms: int) -> bool:
    """``parent + period <= timestamp <= now + drift``."""
    return (
        parent_ts + genesis.block_period_ms <= timestamp_ms <= now_ms + genesis.max_future_drift_ms
    )


def fork_choice_key(total_difficulty: int, block_hash: bytes) -> tuple[int, bytes]:
    """Sort key where the *maximum* wins: heavier total difficulty, then lower hash.

    The hash is inverted byte-wise so that ``max`` picks the lexicographically lower hash.
    """
    return (total_difficulty, bytes(255 - b for b in block_hash))


def header_signature_valid(genesis: Genesis, header: BlockHeader) -> bool:
    """True when ``header.signer`` is an authority and the signature verifies."""
    key = genesis.public_key(header.signer)
    return key is not None and crypto.verify(key, header.signing_bytes(), header.signature)


def check_header_stateless(genesis: Genesis, header: BlockHeader) -> None:
    """Checks needing only the genesis: version, chain id, signer, signature, difficulty.

    Raises ``InvalidBlock`` with reason ``bad_version``, ``wrong_chain``, ``unknown_signer``,
    ``bad_signature`` or ``wrong_difficulty``.
    """
    if header.version != BLOCK_VERSION:
        raise InvalidBlock("bad_version", str(header.version))
    if header.chain_id != genesis.genesis_hash:
        raise InvalidBlock("wrong_chain")
    if header.height < 1:
        raise InvalidBlock("bad_height", "height 0 is the genesis")
    key = genesis.public_key(header.signer)
    if key is None:
        raise InvalidBlock("unknown_signer", f"robot {header.signer}")
    if not crypto.verify(key, header.signing_bytes(), header.signature):
        raise InvalidBlock("bad_signature")
    if header.difficulty != expected_difficulty(genesis, header.height, header.signer):
        raise InvalidBlock("wrong_difficulty", f"{header.difficulty}")


def check_header_against_parent(
    genesis: Genesis,
    header: BlockHeader,
    parent: BlockHeader,
    recent_signers: Sequence[int],
    now_ms: int,
) -> None:
    """Checks of ``header`` against its parent; raise ``InvalidBlock``.

    ``recent_signers``: signers of the parent's ancestry (oldest first, parent last).
    """
    if header.parent_hash != parent.hash:
        raise InvalidBlock("bad_parent")
    if header.height != parent.height + 1:
        raise InvalidBlock("bad_height", f"{header.height} after {parent.height}")
    if not signer_allowed(genesis, recent_signers, header.signer):
        raise InvalidBlock("signer_limit", f"robot {header.signer} signed recently")
    if not timestamp_valid(genesis, parent.timestamp_ms, header.timestamp_ms, now_ms):
        raise InvalidBlock(
            "timestamp", f"{header.timestamp_ms} after parent {parent.timestamp_ms} at {now_ms}"
        )


def validate_header(
    genesis: Genesis,
    header: BlockHeader,
    parent: BlockHeader,
    recent_signers: Sequence[int],
    now_ms: int,
) -> None:
    """All header rules (stateless and against the parent); raise ``InvalidBlock``."""
    check_header_stateless(genesis, header)
    check_header_against_parent(genesis, header, parent, recent_signers, now_ms)
