"""Forks seen on gossip: heights at which more than one distinct block was published.

``ForkLog.add(height, block_hash, signer)`` per gossiped block; ``forks(limit)`` gives the
highest fork heights first as ``(height, ((hash, signer), ...))`` with hashes in first-seen order.
Bounded: only the ``max_heights`` highest heights are tracked, each with at most
``max_per_height`` distinct blocks. Not thread-safe: the read model's lock guards it.
"""

from __future__ import annotations

MAX_TRACKED_HEIGHTS = 10_000
MAX_BLOCKS_PER_HEIGHT = 16

Fork = tuple[int, tuple[tuple[str, int], ...]]
"""``(height, ((block hash, signer), ...))``."""


class ForkLog:
    """Distinct blocks per height; see the module docstring."""

    def __init__(
        self, max_heights: int = MAX_TRACKED_HEIGHTS, max_per_height: int = MAX_BLOCKS_PER_HEIGHT
    ) -> None:
        self._max_heights = max_heights
        self._max_per_height = max_per_height
        self._by_height: dict[int, dict[str, int]] = {}
        self._fork_heights: set[int] = set()

    def add(self, height: int, block_hash: str, signer: int) -> None:
        """Note one gossiped block."""
        blocks = self._by_height.get(height)
        if blocks is None:
            if len(self._by_height) >= self._max_heights:
                lowest = min(self._by_height)
                if height < lowest:
                    return
                del self._by_height[lowest]
                self._fork_heights.discard(lowest)
            blocks = self._by_height[height] = {}
        if block_hash in blocks or len(blocks) >= self._max_per_height:
            return
        blocks[block_hash] = signer
        if len(blocks) > 1:
            self._fork_heights.add(height)

    @property
    def count(self) -> int:
        """Heights (among those tracked) with more than one block."""
        return len(self._fork_heights)

    def forks(self, limit: int) -> list[Fork]:
        """The ``limit`` highest fork heights, highest first."""
        heights = sorted(self._fork_heights, reverse=True)[: max(limit, 0)]
        return [(h, tuple(self._by_height[h].items())) for h in heights]
