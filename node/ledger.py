"""The chain state machine: block tree, fork choice, re-execution, mempool. Pure.

No network, no clock, no threads: every time is an argument (``now_ms``, ``timestamp_ms``,
simulated milliseconds). Feeding two ``Ledger`` objects the same set of blocks, in any order,
gives the same head and the same state root (fork choice is order-independent: heaviest total
difficulty, then lower hash).

The genesis block (height 0) is a fixed, unsigned block derived from the ``Genesis``
(``genesis_block``); real blocks start at height 1.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from node import consensus, crypto
from node.block import BLOCK_VERSION, EMPTY_ROOT, HEADER_SIZE, ZERO_HASH, Block, BlockHeader
from node.block import merkle_root as _merkle_root
from node.errors import InvalidBlock, InvalidTransaction, NodeError
from node.genesis import Genesis
from node.state import LedgerState
from node.transaction import Transaction, verify_transaction

ACCEPTED = "accepted"
DUPLICATE = "duplicate"

EXTENDED = "extended"
REORG = "reorg"
SIDE = "side"
KNOWN = "known"
ORPHAN = "orphan"
INVALID = "invalid"

_BLOCK_OVERHEAD = 2 + 2 + HEADER_SIZE + 4
_TX_OVERHEAD = 4


def genesis_block(genesis: Genesis) -> Block:
    """The unsigned height-0 block of ``genesis`` (its state root is the initial state)."""
    header = BlockHeader(
        version=BLOCK_VERSION,
        chain_id=genesis.genesis_hash,
        height=0,
        parent_hash=ZERO_HASH,
        timestamp_ms=genesis.genesis_time_ms,
        signer=0,
        difficulty=0,
        tx_root=EMPTY_ROOT,
        state_root=LedgerState(genesis).state_root(),
    )
    return Block(header, ())


@dataclass(frozen=True)
class BlockInfo:
    """A block known to be valid, with its position in the tree."""

    block: Block
    total_difficulty: int

    @property
    def hash(self) -> bytes:
        """Block hash."""
        return self.block.hash

    @property
    def height(self) -> int:
        """Block height."""
        return self.block.height


@dataclass(frozen=True)
class Head:
    """The canonical head."""

    hash: bytes
    height: int
    total_difficulty: int
    timestamp_ms: int


@dataclass(frozen=True)
class Equivocation:
    """Evidence: one signer signed two different valid headers at one height."""

    height: int
    signer: int
    hash_a: bytes
    hash_b: bytes


@dataclass(frozen=True)
class ImportResult:
    """Outcome of ``Ledger.import_block``.

    ``status``: ``extended`` (new head on top of the old one), ``reorg`` (new head on another
    branch; ``depth`` old canonical blocks left the chain, ``orphaned_tx_ids`` were in them and
    not in the new chain, ``requeued`` of those went back to the mempool, ``reincluded`` of the
    old blocks' txs are also in the new chain), ``side`` (valid, lighter branch), ``known``,
    ``orphan`` (parent unknown, pooled; ``reason="orphan_pool_full"`` when dropped) or
    ``invalid`` (``reason`` is an ``InvalidBlock`` code). ``connected`` holds the results of
    pooled orphans that this block allowed to connect.
    """

    status: str
    block_hash: bytes
    height: int
    reason: str | None = None
    detail: str = ""
    depth: int = 0
    orphaned_tx_ids: tuple[bytes, ...] = ()
    requeued: int = 0
    reincluded: int = 0
    connected: tuple[ImportResult, ...] = ()

    @property
    def accepted(self) -> bool:
        """True when the block is (now) in the tree: extended, reorg, side or known."""
        return self.status in (EXTENDED, REORG, SIDE, KNOWN)


class Ledger:
    """Block tree + canonical chain + head state + mempool + orphan pool for one genesis."""

    def __init__(
        self,
        genesis: Genesis,
        *,
        state_cache_size: int = 64,
        max_mempool: int = 4096,
        max_orphans: int = 256,
        max_nonce_ahead: int = 64,
        max_per_sender: int | None = None,
        max_gap_age_blocks: int = 32,
        checkpoint_interval: int = 32,
        max_invalid_memo: int = 1024,
        max_twins: int = 2,
        max_equivocations: int = 256,
        max_capped: int = 64,
        orphan_ttl_ms: int = 120_000,
        reexec_budget: int | None = None,
    ) -> None:
        self.genesis = genesis
        self.state_cache_size = state_cache_size
        self.max_mempool = max_mempool
        self.max_orphans = max_orphans
        self.max_orphans_per_signer = max(1, max_orphans // genesis.n)
        """Orphans one signer's blocks may hold in the pool (its fair share)."""
        self.orphan_ttl_ms = orphan_ttl_ms
        """Local time an orphan waits for its parent before it is dropped (``expired_orphans``)."""
        self.max_nonce_ahead = max_nonce_ahead
        self.max_per_sender = max_nonce_ahead + 1 if max_per_sender is None else max_per_sender
        """Mempool slots of one sender (default: its whole nonce window)."""
        self.max_gap_age_blocks = max_gap_age_blocks
        """Blocks a transaction may wait behind a missing nonce of its sender before expiry."""
        self.checkpoint_interval = checkpoint_interval
        """Canonical heights whose post-state is kept for good, so that the state of any
        canonical block is at most this many re-executions away."""
        self.max_invalid_memo = max_invalid_memo
        self.reexec_budget = 4 * checkpoint_interval if reexec_budget is None else reexec_budget
        """Ancestor re-executions one signer's blocks may cost before a refill: a token bucket
        per signer holding at most this many, refilled by ``checkpoint_interval`` per block
        period of local time. A block whose parent's state is not at hand and costs more than
        its signer holds is refused (``reexec_budget``, not remembered: it may come again)."""
        self.max_twins = max_twins
        """Blocks one signer may have in the tree on one parent: the first and, as evidence,
        one twin. More are refused (``equivocation_cap``) and held (``max_capped``) in case a
        block signed by someone else builds on them."""
        self.max_equivocations = max_equivocations
        self.max_capped = max_capped
        gblock = genesis_block(genesis)
        self._genesis_hash = gblock.hash
        self._genesis_state = LedgerState(genesis)
        self._nodes: dict[bytes, BlockInfo] = {gblock.hash: BlockInfo(gblock, 0)}
        self._canonical: list[bytes] = [gblock.hash]
        self._state = self._genesis_state
        self._cache: OrderedDict[bytes, LedgerState] = OrderedDict()
        self._checkpoints: dict[bytes, LedgerState] = {}
        self._invalid_memo: OrderedDict[bytes, tuple[str, str]] = OrderedDict()
        """Blocks known to be invalid: ``_memo_key`` -> (reason, detail), least recent first."""
        self._mempool: dict[bytes, Transaction] = {}
        self._slots: dict[int, dict[int, bytes]] = {}
        """Mempool index: sender -> nonce -> tx id (one transaction per (sender, nonce))."""
        self._admitted_at: dict[bytes, int] = {}
        """Mempool tx id -> head height when it was admitted (gap-nonce expiry)."""
        self.evicted_txs = 0
        self.expired_txs = 0
        self._orphans: dict[bytes, dict[bytes, Block]] = {}
        self._orphan_count = 0
        self._orphan_meta: dict[bytes, tuple[int, int]] = {}
        """Pooled orphan hash -> (local time pooled, signer)."""
        self._orphans_by_signer: dict[int, int] = {}
        self.expired_orphans = 0
        self._by_signer_height: dict[tuple[int, int], bytes] = {}
        self._equivocation_keys: set[tuple[int, int, bytes, bytes]] = set()
        self.equivocations: list[Equivocation] = []
        """Equivocations seen, the first ``max_equivocations`` (``equivocations_dropped``)."""
        self.equivocations_dropped = 0
        self._twins: dict[tuple[int, bytes], int] = {}
        """``(signer, parent hash)`` -> blocks of that signer on that parent in the tree."""
        self._capped: OrderedDict[bytes, Block] = OrderedDict()
        self._reexec_tokens: dict[int, tuple[float, int]] = {}
        """Signer -> (tokens, local time of the last refill) of the re-execution budget."""
        """Blocks refused by the twin cap, by hash (least recent first)."""
        self.rejected_blocks: dict[str, int] = {}
        self.rejected_txs: dict[str, int] = {}
        self._next_block_memo: tuple[tuple[bytes, int], int | None] | None = None
        self._head_memo: Head | None = None

    # -- queries -------------------------------------------------------------------------------

    @property
    def head(self) -> Head:
        """The canonical head (one value object per tip, reused until the tip changes)."""
        tip = self._canonical[-1]
        cached = self._head_memo
        if cached is not None and cached.hash == tip:
            return cached
        info = self._nodes[tip]
        head = Head(info.hash, info.height, info.total_difficulty, info.block.header.timestamp_ms)
        self._head_memo = head
        return head

    @property
    def state(self) -> LedgerState:
        """Post-state of the head. Read-only: ``copy()`` it before changing anything."""
        return self._state

    @property
    def genesis_block_hash(self) -> bytes:
        """Hash of the height-0 block."""
        return self._genesis_hash

    def canonical_block(self, height: int) -> Block | None:
        """The canonical block at ``height`` (0 is the genesis block), or None."""
        if 0 <= height < len(self._canonical):
            return self._nodes[self._canonical[height]].block
        return None

    def block(self, block_hash: bytes) -> Block | None:
        """A valid known block by hash (any branch), or None."""
        info = self._nodes.get(block_hash)
        return info.block if info else None

    def block_info(self, block_hash: bytes) -> BlockInfo | None:
        """Tree entry of a block, or None."""
        return self._nodes.get(block_hash)

    def canonical_hashes(self) -> tuple[bytes, ...]:
        """Hashes of the canonical chain from genesis (index = height)."""
        return tuple(self._canonical)

    def is_canonical(self, block_hash: bytes) -> bool:
        """True when ``block_hash`` is on the canonical chain."""
        info = self._nodes.get(block_hash)
        return (
            info is not None
            and info.height < len(self._canonical)
            and self._canonical[info.height] == block_hash
        )

    @property
    def block_count(self) -> int:
        """Valid known blocks, genesis included."""
        return len(self._nodes)

    @property
    def invalid_memo_size(self) -> int:
        """Blocks remembered as invalid (at most ``max_invalid_memo``)."""
        return len(self._invalid_memo)

    @property
    def orphan_count(self) -> int:
        """Blocks waiting for their parent."""
        return self._orphan_count

    def mempool_transactions(self) -> tuple[Transaction, ...]:
        """Mempool content in ``(sender, nonce, tx id)`` order."""
        return tuple(sorted(self._mempool.values(), key=_tx_order))

    def in_mempool(self, tx_id: bytes) -> bool:
        """True when the mempool holds ``tx_id``."""
        return tx_id in self._mempool

    def locator(self) -> tuple[bytes, ...]:
        """Canonical hashes at heights head, head-1, head-2, head-4, head-8, ..., genesis."""
        top = len(self._canonical) - 1
        out = [self._canonical[top]]
        offset = 1
        while top - offset > 0:
            out.append(self._canonical[top - offset])
            offset *= 2
        if top > 0:
            out.append(self._canonical[0])
        return tuple(out)

    def blocks_after_locator(self, locator: Sequence[bytes], limit: int = 64) -> tuple[Block, ...]:
        """Canonical blocks after the first locator hash on our chain (genesis if none)."""
        start = 1
        for h in locator:
            if self.is_canonical(h):
                start = self._nodes[h].height + 1
                break
        end = min(len(self._canonical), start + max(0, limit))
        return tuple(self._nodes[self._canonical[i]].block for i in range(start, end))

    # -- mempool -------------------------------------------------------------------------------

    def add_transaction(self, tx: Transaction) -> str:
        """Admit ``tx`` to the mempool; return ``"accepted"``, ``"duplicate"`` or a reason.

        Reasons: the ``InvalidTransaction`` codes of ``verify_transaction``, ``replay`` (nonce
        already used in the head state), ``nonce_too_far`` (more than ``max_nonce_ahead``
        ahead), ``nonce_taken`` (the mempool holds another transaction of that sender at that
        nonce: first seen wins), ``sender_quota`` (the sender holds ``max_per_sender``),
        ``mempool_full``. Rejections are counted in ``rejected_txs``.

        Fairness: a full mempool makes room by evicting the highest-nonce transaction of the
        sender holding the most, when that sender holds at least two more than ``tx``'s sender,
        so one sender's flood never keeps another's transaction out (``evicted_txs``).
        """
        if tx.tx_id in self._mempool:
            return DUPLICATE
        if tx.chain_id != self.genesis.genesis_hash:
            return self._reject_tx("wrong_chain")
        # Cheap refusals first: a flood at used, taken or far nonces costs no signature check.
        refusal = self._nonce_refusal(tx)
        if refusal is not None:
            return self._reject_tx(refusal)
        try:
            verify_transaction(self.genesis, tx)
        except InvalidTransaction as exc:
            return self._reject_tx(exc.reason)
        return self._admit(tx)

    def _nonce_refusal(self, tx: Transaction) -> str | None:
        expected = self._state.next_nonce(tx.sender)
        if tx.nonce < expected:
            return "replay"
        if tx.nonce > expected + self.max_nonce_ahead:
            return "nonce_too_far"
        slots = self._slots.get(tx.sender, {})
        if tx.nonce in slots:
            return "nonce_taken"
        if len(slots) >= self.max_per_sender:
            return "sender_quota"
        return None

    def _admit(self, tx: Transaction) -> str:
        expected = self._state.next_nonce(tx.sender)
        if tx.nonce < expected:
            return self._reject_tx("replay")
        if tx.nonce > expected + self.max_nonce_ahead:
            return self._reject_tx("nonce_too_far")
        if tx.tx_id in self._mempool:
            return DUPLICATE
        slots = self._slots.get(tx.sender, {})
        if tx.nonce in slots:
            return self._reject_tx("nonce_taken")
        if len(slots) >= self.max_per_sender:
            return self._reject_tx("sender_quota")
        if len(self._mempool) >= self.max_mempool and not self._evict_for(tx.sender):
            return self._reject_tx("mempool_full")
        self._mempool[tx.tx_id] = tx
        self._slots.setdefault(tx.sender, {})[tx.nonce] = tx.tx_id
        self._admitted_at[tx.tx_id] = len(self._canonical) - 1
        return ACCEPTED

    def _evict_for(self, sender: int) -> bool:
        """Free one slot for ``sender`` from the largest sender, if that is fair."""
        own = len(self._slots.get(sender, ()))
        top = max(self._slots, key=lambda s: (len(self._slots[s]), s), default=None)
        if top is None or len(self._slots[top]) < own + 2:
            return False
        self._drop_tx(self._slots[top][max(self._slots[top])])
        self.evicted_txs += 1
        return True

    def _drop_tx(self, tx_id: bytes) -> None:
        tx = self._mempool.pop(tx_id)
        del self._admitted_at[tx_id]
        slots = self._slots[tx.sender]
        del slots[tx.nonce]
        if not slots:
            del self._slots[tx.sender]

    def _reject_tx(self, reason: str) -> str:
        self.rejected_txs[reason] = self.rejected_txs.get(reason, 0) + 1
        return reason

    def _prune_mempool(self) -> None:
        """Drop transactions whose nonce the head used, and expire those waiting behind a
        missing nonce of their sender for more than ``max_gap_age_blocks``."""
        height = len(self._canonical) - 1
        stale: list[bytes] = []
        for sender, slots in self._slots.items():
            nxt = self._state.next_nonce(sender)
            for nonce in sorted(slots):
                tid = slots[nonce]
                if nonce < nxt:
                    stale.append(tid)
                elif nonce == nxt:
                    nxt += 1  # includable now (or after its predecessors)
                elif height - self._admitted_at[tid] > self.max_gap_age_blocks:
                    stale.append(tid)
                    self.expired_txs += 1
        for tid in stale:
            self._drop_tx(tid)

    # -- block import --------------------------------------------------------------------------

    def import_block(self, block: Block, now_ms: int) -> ImportResult:
        """Validate and import ``block`` at local time ``now_ms``; see ``ImportResult``."""
        h = block.hash
        if h in self._nodes:
            return ImportResult(KNOWN, h, block.height)
        if self._orphan_count:
            self._expire_orphans(now_ms)
        pooled = self._orphans.get(block.header.parent_hash)
        if pooled is not None and h in pooled:
            return ImportResult(ORPHAN, h, block.height)
        memo_key = _memo_key(block)
        known_bad = self._invalid_memo.get(memo_key)
        if known_bad is not None:
            self._invalid_memo.move_to_end(memo_key)
            return self._invalid(block, InvalidBlock(*known_bad))
        try:
            self._check_stateless(block)
        except InvalidBlock as exc:
            return self._invalid(block, exc)
        parent = self._nodes.get(block.header.parent_hash)
        held: tuple[ImportResult, ...] = ()
        if parent is None:
            held = self._connect_capped(block.header.parent_hash, now_ms)
            parent = self._nodes.get(block.header.parent_hash)
        if parent is None:
            return self._pool_orphan(block, now_ms)
        result = self._connect(block, parent, now_ms)
        if not result.accepted:
            return result
        connected = held + self._connect_orphans(h, now_ms)
        if connected:
            result = _with_connected(result, connected)
        return result

    def _connect_capped(self, block_hash: bytes, now_ms: int) -> tuple[ImportResult, ...]:
        """Connect a block refused by the twin cap because another block builds on it (an
        honest node had it as its head: following it keeps the swarm on one chain)."""
        held = self._capped.pop(block_hash, None)
        if held is None or held.header.parent_hash not in self._nodes:
            return ()
        parent = self._nodes[held.header.parent_hash]
        return (self._connect(held, parent, now_ms, over_cap=True),)

    def _invalid(self, block: Block, exc: InvalidBlock) -> ImportResult:
        """Count the refusal; remember it unless it may change (``_UNMEMOISED``)."""
        self.rejected_blocks[exc.reason] = self.rejected_blocks.get(exc.reason, 0) + 1
        if exc.reason not in _UNMEMOISED:
            key = _memo_key(block)
            self._invalid_memo[key] = (exc.reason, exc.detail)
            self._invalid_memo.move_to_end(key)
            while len(self._invalid_memo) > self.max_invalid_memo:
                self._invalid_memo.popitem(last=False)
        return ImportResult(INVALID, block.hash, block.height, exc.reason, exc.detail)

    def _check_stateless(self, block: Block) -> None:
        g = self.genesis
        consensus.check_header_stateless(g, block.header)
        if len(block.transactions) > g.max_block_txs:
            raise InvalidBlock("too_large", f"{len(block.transactions)} transactions")
        if block.size > g.max_block_bytes:
            raise InvalidBlock("too_large", f"{block.size} bytes")
        if block.computed_tx_root() != block.header.tx_root:
            raise InvalidBlock("bad_tx_root")

    def _pool_orphan(self, block: Block, now_ms: int) -> ImportResult:
        signer = block.header.signer
        reason = None
        if self._orphan_count >= self.max_orphans:
            reason = "orphan_pool_full"
        elif self._orphans_by_signer.get(signer, 0) >= self.max_orphans_per_signer:
            reason = "orphan_quota"
        if reason is not None:
            self.rejected_blocks[reason] = self.rejected_blocks.get(reason, 0) + 1
            return ImportResult(ORPHAN, block.hash, block.height, reason)
        self._orphans.setdefault(block.header.parent_hash, {})[block.hash] = block
        self._orphan_count += 1
        self._orphan_meta[block.hash] = (now_ms, signer)
        self._orphans_by_signer[signer] = self._orphans_by_signer.get(signer, 0) + 1
        return ImportResult(ORPHAN, block.hash, block.height)

    def _unpool(self, block_hash: bytes) -> None:
        """Forget the pool's bookkeeping of an orphan leaving it."""
        _, signer = self._orphan_meta.pop(block_hash)
        self._orphan_count -= 1
        left = self._orphans_by_signer[signer] - 1
        if left:
            self._orphans_by_signer[signer] = left
        else:
            del self._orphans_by_signer[signer]

    def _expire_orphans(self, now_ms: int) -> None:
        """Drop the orphans that waited longer than ``orphan_ttl_ms``."""
        deadline = now_ms - self.orphan_ttl_ms
        for parent_hash in [
            p
            for p, w in self._orphans.items()
            if any(self._orphan_meta[h][0] < deadline for h in w)
        ]:
            waiting = self._orphans[parent_hash]
            for h in [h for h in waiting if self._orphan_meta[h][0] < deadline]:
                del waiting[h]
                self._unpool(h)
                self.expired_orphans += 1
            if not waiting:
                del self._orphans[parent_hash]

    def _connect_orphans(self, parent_hash: bytes, now_ms: int) -> tuple[ImportResult, ...]:
        results: list[ImportResult] = []
        queue = [parent_hash]
        while queue:
            ph = queue.pop(0)
            waiting = self._orphans.pop(ph, None)
            if not waiting:
                continue
            for bh in waiting:
                self._unpool(bh)
            for bh in sorted(waiting):
                child = waiting[bh]
                res = self._connect(child, self._nodes[ph], now_ms)
                results.append(res)
                if res.accepted:
                    queue.append(bh)
        return tuple(results)

    def _connect(
        self, block: Block, parent: BlockInfo, now_ms: int, over_cap: bool = False
    ) -> ImportResult:
        """Validate ``block`` against its (known) parent and insert it into the tree: the
        header rules and the twin cap first, re-execution last."""
        g = self.genesis
        header = block.header
        twin_key = (header.signer, header.parent_hash)
        try:
            recent = self._recent_signers(parent.hash, g.signer_limit - 1)
            consensus.check_header_against_parent(g, header, parent.block.header, recent, now_ms)
            if not over_cap and self._twins.get(twin_key, 0) >= self.max_twins:
                self._capped[block.hash] = block
                self._capped.move_to_end(block.hash)
                while len(self._capped) > self.max_capped:
                    self._capped.popitem(last=False)
                raise InvalidBlock("equivocation_cap", f"robot {header.signer} on this parent")
            self._charge_reexecution(header.signer, parent.hash, now_ms)
            state = self._execute(block, self._state_at(parent.hash), verify=True)
            if state.state_root() != header.state_root:
                raise InvalidBlock("bad_state_root")
        except InvalidBlock as exc:
            return self._invalid(block, exc)

        h = block.hash
        info = BlockInfo(block, parent.total_difficulty + header.difficulty)
        self._nodes[h] = info
        self._twins[twin_key] = self._twins.get(twin_key, 0) + 1
        self._remember_state(h, state)
        self._note_equivocation(header)

        head = self._nodes[self._canonical[-1]]
        new_key = consensus.fork_choice_key(info.total_difficulty, h)
        if new_key <= consensus.fork_choice_key(head.total_difficulty, head.hash):
            return ImportResult(SIDE, h, block.height)
        if header.parent_hash == head.hash:
            self._canonical.append(h)
            self._state = state
            self._checkpoint(info, state)
            self._prune_mempool()
            return ImportResult(EXTENDED, h, block.height)
        return self._reorg(info, state)

    def _reorg(self, info: BlockInfo, state: LedgerState) -> ImportResult:
        branch: list[bytes] = []
        cursor = info
        while not (
            cursor.height < len(self._canonical) and self._canonical[cursor.height] == cursor.hash
        ):
            branch.append(cursor.hash)
            cursor = self._nodes[cursor.block.header.parent_hash]
        fork_height = cursor.height
        branch.reverse()
        removed = self._canonical[fork_height + 1 :]
        self._canonical = self._canonical[: fork_height + 1] + branch
        self._state = state
        self._checkpoint(info, state)
        new_ids = {tid for bh in branch for tid in self._nodes[bh].block.tx_ids}
        old_txs = [tx for bh in removed for tx in self._nodes[bh].block.transactions]
        orphaned = [tx for tx in old_txs if tx.tx_id not in new_ids]
        reincluded = len(old_txs) - len(orphaned)
        requeued = sum(1 for tx in orphaned if self._admit(tx) == ACCEPTED)
        self._prune_mempool()
        return ImportResult(
            REORG,
            info.hash,
            info.height,
            depth=len(removed),
            orphaned_tx_ids=tuple(tx.tx_id for tx in orphaned),
            requeued=requeued,
            reincluded=reincluded,
        )

    def _note_equivocation(self, header: BlockHeader) -> None:
        key = (header.height, header.signer)
        first = self._by_signer_height.setdefault(key, header.hash)
        if first != header.hash:
            a, b = sorted((first, header.hash))
            ekey = (header.height, header.signer, a, b)
            if ekey not in self._equivocation_keys:
                if len(self.equivocations) >= self.max_equivocations:
                    self.equivocations_dropped += 1
                    return
                self._equivocation_keys.add(ekey)
                self.equivocations.append(Equivocation(header.height, header.signer, a, b))

    def _recent_signers(self, block_hash: bytes, count: int) -> tuple[int, ...]:
        """Signers of ``block_hash`` and its ancestors, at most ``count``, oldest first."""
        out: list[int] = []
        info = self._nodes[block_hash]
        while len(out) < count and info.height > 0:
            out.append(info.block.header.signer)
            info = self._nodes[info.block.header.parent_hash]
        out.reverse()
        return tuple(out)

    # -- state re-execution --------------------------------------------------------------------

    def _execute(self, block: Block, parent_state: LedgerState, verify: bool) -> LedgerState:
        state = parent_state.copy()
        for i, tx in enumerate(block.transactions):
            try:
                if verify:
                    verify_transaction(self.genesis, tx)
                state.apply_transaction(tx, block.height)
            except InvalidTransaction as exc:
                raise InvalidBlock("bad_tx", f"tx {i}: {exc}") from exc
        return state

    def _remember_state(self, block_hash: bytes, state: LedgerState) -> None:
        self._cache[block_hash] = state
        self._cache.move_to_end(block_hash)
        while len(self._cache) > self.state_cache_size:
            self._cache.popitem(last=False)

    def _charge_reexecution(self, signer: int, parent_hash: bytes, now_ms: int) -> None:
        """Take the ancestor re-executions ``parent_hash``'s state needs from ``signer``'s
        budget (``reexec_budget``); ``InvalidBlock("reexec_budget")`` when it holds too few."""
        cost = self._reexecution_cost(parent_hash)
        if cost == 0:
            return
        cap = self.reexec_budget
        tokens, last = self._reexec_tokens.get(signer, (float(cap), now_ms))
        refill = max(0, now_ms - last) * self.checkpoint_interval / self.genesis.block_period_ms
        tokens = min(float(cap), tokens + refill)
        if cost > tokens:
            self._reexec_tokens[signer] = (tokens, now_ms)
            raise InvalidBlock("reexec_budget", f"robot {signer}: {cost} re-executions")
        self._reexec_tokens[signer] = (tokens - cost, now_ms)  # a time going back: no refill

    def _reexecution_cost(self, block_hash: bytes) -> int:
        """Blocks ``_state_at(block_hash)`` would re-execute (0 when its state is at hand)."""
        cost = 0
        cursor = block_hash
        while not (
            cursor == self._canonical[-1]
            or cursor == self._genesis_hash
            or cursor in self._cache
            or cursor in self._checkpoints
        ):
            cost += 1
            cursor = self._nodes[cursor].block.header.parent_hash
        return cost

    def _checkpoint(self, info: BlockInfo, state: LedgerState) -> None:
        """Keep the post-state of a new canonical head at a checkpoint height for good."""
        if info.height % self.checkpoint_interval == 0:
            self._checkpoints[info.hash] = state

    def _state_at(self, block_hash: bytes) -> LedgerState:
        """Post-state of a known block (read-only), re-executing from the nearest cached one."""
        if block_hash == self._canonical[-1]:
            return self._state
        if block_hash == self._genesis_hash:
            return self._genesis_state
        cached = self._cache.get(block_hash) or self._checkpoints.get(block_hash)
        if cached is not None:
            if block_hash in self._cache:
                self._cache.move_to_end(block_hash)
            return cached
        path: list[Block] = []
        cursor = self._nodes[block_hash]
        base: LedgerState | None = None
        while base is None:
            path.append(cursor.block)
            cursor = self._nodes[cursor.block.header.parent_hash]
            if cursor.hash == self._genesis_hash:
                base = self._genesis_state
            elif cursor.hash == self._canonical[-1]:
                base = self._state
            else:
                base = self._cache.get(cursor.hash) or self._checkpoints.get(cursor.hash)
        state = base
        for blk in reversed(path):
            state = self._execute(blk, state, verify=False)
        self._remember_state(block_hash, state)
        return state

    def state_at(self, block_hash: bytes) -> LedgerState | None:
        """Post-state of any known block (read-only), or None if unknown."""
        if block_hash not in self._nodes:
            return None
        return self._state_at(block_hash)

    # -- block production ----------------------------------------------------------------------

    def can_sign(self, signer_id: int, height: int | None = None) -> bool:
        """True when ``signer_id`` may sign canonical block ``height`` (default head + 1)."""
        top = len(self._canonical) - 1
        h = top + 1 if height is None else height
        if not self.genesis.is_authority(signer_id) or not 1 <= h <= top + 1:
            return False
        window = self.genesis.signer_limit - 1
        lo = max(1, h - window)
        recent = [self._nodes[self._canonical[i]].block.header.signer for i in range(lo, h)]
        return consensus.signer_allowed(self.genesis, recent, signer_id)

    def next_block_time_ms(self, signer_id: int) -> int | None:
        """Earliest timestamp at which ``signer_id`` should sign on the head (None: may not).

        A function of the head alone, so it is memoised per ``(head hash, signer)``: nodes ask
        on every clock tick.
        """
        head = self.head
        memo_key = (head.hash, signer_id)
        if self._next_block_memo is not None and self._next_block_memo[0] == memo_key:
            return self._next_block_memo[1]
        due = None
        if self.can_sign(signer_id):
            due = consensus.earliest_timestamp_ms(
                self.genesis, head.timestamp_ms, head.height + 1, signer_id
            )
        self._next_block_memo = (memo_key, due)
        return due

    def build_block(self, signer_id: int, seed: bytes, timestamp_ms: int) -> Block | None:
        """Build and sign a block on the head with mempool txs; None when not allowed.

        Not allowed: not an authority, the signer limit, or ``timestamp_ms`` earlier than
        ``head + period``. Transactions are taken in ``(sender, nonce, tx id)`` order when their
        nonce is the sender's next one, within the count and size limits. The block is *not*
        imported: pass it to ``import_block``. ``NodeError`` if ``seed`` is not the key of
        ``signer_id``.
        """
        g = self.genesis
        key = g.public_key(signer_id)
        if key is None or not self.can_sign(signer_id):
            return None
        if crypto.public_key(seed) != key:
            raise NodeError(f"seed is not the key of robot {signer_id}")
        head = self.head
        if timestamp_ms < head.timestamp_ms + g.block_period_ms:
            return None
        height = head.height + 1
        state = self._state.copy()
        chosen: list[Transaction] = []
        size = _BLOCK_OVERHEAD
        for tx in self.mempool_transactions():
            if len(chosen) >= g.max_block_txs:
                break
            if tx.nonce != state.next_nonce(tx.sender):
                continue
            if size + _TX_OVERHEAD + tx.size > g.max_block_bytes:
                continue
            try:
                state.apply_transaction(tx, height)
            except InvalidTransaction:  # pragma: no cover - nonce checked above
                continue
            chosen.append(tx)
            size += _TX_OVERHEAD + tx.size
        header = BlockHeader(
            version=BLOCK_VERSION,
            chain_id=g.genesis_hash,
            height=height,
            parent_hash=head.hash,
            timestamp_ms=timestamp_ms,
            signer=signer_id,
            difficulty=consensus.expected_difficulty(g, height, signer_id),
            tx_root=_merkle_root([tx.tx_id for tx in chosen]),
            state_root=state.state_root(),
        ).signed(seed)
        return Block(header, tuple(chosen))

    def import_blocks(self, blocks: Iterable[Block], now_ms: int) -> list[ImportResult]:
        """``import_block`` each in turn."""
        return [self.import_block(b, now_ms) for b in blocks]


_UNMEMOISED = frozenset(
    {"timestamp", "bad_tx_root", "too_large", "equivocation_cap", "reexec_budget"}
)
"""Refusals not remembered: a future timestamp becomes valid as time passes, a block whose
transactions do not match its header's tx root says nothing about that header, a capped
twin may be connected later (``_connect_capped``) and a budget refills."""


def _memo_key(block: Block) -> bytes:
    """What identifies a block's full content: its hash (which binds the tx ids through the tx
    root) and its transactions' signatures (which tx ids exclude). A malleated copy of a valid
    block thus never poisons the memo for the genuine one."""
    signatures = b"".join(tx.signature for tx in block.transactions)
    return block.hash + crypto.sha256(signatures)


def _tx_order(tx: Transaction) -> tuple[int, int, bytes]:
    return (tx.sender, tx.nonce, tx.tx_id)


def _with_connected(result: ImportResult, connected: tuple[ImportResult, ...]) -> ImportResult:
    return ImportResult(
        result.status,
        result.block_hash,
        result.height,
        result.reason,
        result.detail,
        result.depth,
        result.orphaned_tx_ids,
        result.requeued,
        result.reincluded,
        connected,
    )
