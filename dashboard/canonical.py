"""The tail of one node's canonical chain as its own ``chain`` queryable served it.

``CanonicalChain`` keeps at most ``capacity`` blocks, ascending and contiguous (each block's
``parent_hash`` is the hash of the one before it, heights step by one). ``merge(blocks)`` takes a
``SyncReply``'s blocks (``node.wire.decode_sync_reply`` → ``block_to_json`` → ``BlockDoc``): the
canonical blocks after the first hash of our locator that is on the node's chain. So a reply
whose first block's parent we hold extends the tail from that parent (replacing what followed it:
a reorg); any other reply starts a new tail. ``locator()`` gives the hashes to ask with (tip,
tip-1, tip-2, tip-4, ... like ``node.ledger.Ledger.locator``, within what is kept).

Not thread-safe: the read model's lock guards it.
"""

from __future__ import annotations

from itertools import pairwise

from dashboard.documents import BlockDoc

MAX_CHAIN_BLOCKS = 200
"""Canonical blocks kept per node."""


class BrokenReply(ValueError):
    """A reply whose blocks are not one contiguous ascending run."""


class CanonicalChain:
    """The last ``capacity`` canonical blocks of one node; see the module docstring."""

    def __init__(self, capacity: int = MAX_CHAIN_BLOCKS) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.capacity = capacity
        self._blocks: list[BlockDoc] = []
        self._by_hash: dict[str, int] = {}
        self._tx_block: dict[str, int] = {}

    def __len__(self) -> int:
        return len(self._blocks)

    @property
    def tip(self) -> BlockDoc | None:
        """The highest block kept."""
        return self._blocks[-1] if self._blocks else None

    def __contains__(self, block_hash: object) -> bool:
        return isinstance(block_hash, str) and block_hash.lower() in self._by_hash

    def merge(self, blocks: list[BlockDoc]) -> int:
        """Fold in one reply (ascending); return how many blocks were new.

        Raises ``BrokenReply`` (and changes nothing) when ``blocks`` is not contiguous.
        """
        if not blocks:
            return 0
        for prev, block in pairwise(blocks):
            if block.parent_hash != prev.hash or block.height != prev.height + 1:
                raise BrokenReply(f"block at height {block.height} does not follow its parent")
        first = blocks[0]
        anchor = self._by_hash.get(first.parent_hash)
        if anchor is not None and self._blocks[anchor].height + 1 == first.height:
            kept = self._blocks[: anchor + 1]
        else:
            kept = []
        new = sum(1 for b in blocks if b.hash not in self._by_hash)
        self._blocks = (kept + blocks)[-self.capacity :]
        self._by_hash = {b.hash: i for i, b in enumerate(self._blocks)}
        self._tx_block = {tx.tx_id: i for i, b in enumerate(self._blocks) for tx in b.transactions}
        return new

    def locator(self, max_hashes: int) -> list[str]:
        """Hex hashes at tip, tip-1, tip-2, tip-4, ... and the oldest kept (at most
        ``max_hashes``, newest first)."""
        top = len(self._blocks) - 1
        if top < 0 or max_hashes < 1:
            return []
        indexes = [top]
        offset = 1
        while top - offset > 0 and len(indexes) < max_hashes - 1:
            indexes.append(top - offset)
            offset *= 2
        if top > 0 and len(indexes) < max_hashes:
            indexes.append(0)
        return [self._blocks[i].hash for i in indexes]

    def blocks(self, from_height: int, limit: int) -> list[BlockDoc]:
        """Kept blocks with height >= ``from_height``, ascending, at most ``limit``."""
        if not self._blocks or limit <= 0:
            return []
        start = max(0, from_height - self._blocks[0].height)
        return self._blocks[start : start + limit]

    def by_height(self, height: int) -> BlockDoc | None:
        """The kept block at ``height``."""
        if not self._blocks:
            return None
        i = height - self._blocks[0].height
        return self._blocks[i] if 0 <= i < len(self._blocks) else None

    def by_hash(self, block_hash: str) -> BlockDoc | None:
        """The kept block with hash ``block_hash`` (hex, any case)."""
        i = self._by_hash.get(block_hash.lower())
        return self._blocks[i] if i is not None else None

    def block_of_tx(self, tx_id: str) -> BlockDoc | None:
        """The kept block holding ``tx_id`` (hex, any case)."""
        i = self._tx_block.get(tx_id.lower())
        return self._blocks[i] if i is not None else None
