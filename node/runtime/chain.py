"""Chain gossip and sync: transactions, blocks and heads from peers, and catching up.

Inputs: peers' ``tx``, ``block`` and ``head`` publications (``handle_tx``, ``handle_block``,
``handle_head``; ``DecodeError`` on bad bytes), our own blocks (``import_block``), sync queries
on ``robot/<us>/chain`` (``serve_sync``) and the replies to ours (``handle_sync_reply``,
``sync_done``). Outputs: accepted blocks stored (``NodeStore.put_block``) and relayed on
``robot/<us>/block``; accepted transactions relayed on ``robot/<us>/tx`` after the mempool was
persisted; ``Request``s tagged ``sync:<peer>`` carrying a ``SyncRequest`` (our locator) to a
peer whose head is heavier (or ties with a lower hash) or whose block was an orphan; head
announcements (``announce_head``: our head and pose-graph summary) and, when a peer comes into
range, our head and up to ``max_mempool_push`` mempool transactions (``on_rendezvous``).
Counters: ``tx_accepted``, ``blocks_imported``, ``block_orphan``, ``reorgs``,
``reorg_depth_max``, ``sync_requests``.
"""

from __future__ import annotations

from collections.abc import Callable

from node.block import Block
from node.errors import DecodeError, StoreError
from node.ledger import INVALID, KNOWN, ORPHAN
from node.mapping.pose_graph import PoseGraph
from node.runtime.context import NodeContext
from node.runtime.documents import Documents
from node.runtime.pose_graph_relay import pose_graph_summary
from node.runtime.proximity import Proximity
from node.transaction import Transaction
from node.wire import HeadAnnouncement, SyncRequest, decode_sync_reply, encode_sync_reply

SYNC_TAG = "sync"
"""Tag prefix of our sync requests: ``sync:<peer>``."""


class ChainGossip:
    """Keeps one node's ledger in step with its neighbours'."""

    def __init__(
        self,
        ctx: NodeContext,
        proximity: Proximity,
        pose_graph: PoseGraph,
        documents: Documents,
        persist_mempool: Callable[[], None],
    ) -> None:
        self._ctx = ctx
        self._proximity = proximity
        self._pose_graph = pose_graph
        self._documents = documents
        self._persist_mempool = persist_mempool
        self._sync_pending: set[int] = set()

    # -- gossip ------------------------------------------------------------------------------------

    def handle_tx(self, payload: bytes) -> None:
        """A peer's transaction: admitted, persisted and relayed, or counted as a drop."""
        ctx = self._ctx
        tx = Transaction.decode(payload, ctx.genesis.max_tx_bytes)
        verdict = ctx.ledger.add_transaction(tx)
        if verdict == "accepted":
            ctx.counters["tx_accepted"] += 1
            self._persist_mempool()
            ctx.publish("tx", payload)  # relay to our own neighbours
        elif verdict != "duplicate":
            ctx.drop(f"tx:{verdict}")

    def handle_block(self, source: int, payload: bytes) -> None:
        """A block ``source`` published (ours to relay when accepted)."""
        genesis = self._ctx.genesis
        block = Block.decode(
            payload,
            max_txs=genesis.max_block_txs,
            max_tx_bytes=genesis.max_tx_bytes,
        )
        self.import_block(block, relay=True, source=source)

    def import_block(self, block: Block, relay: bool, source: int | None = None) -> bool:
        """Import a block; persist and relay it when accepted. True when something changed.

        An orphan from ``source`` makes us ask ``source`` for the blocks in between.
        """
        ctx = self._ctx
        ledger, counters = ctx.ledger, ctx.counters
        result = ledger.import_block(block, ctx.now_ms())
        if result.status == INVALID:
            ctx.drop(f"block:{result.reason}", result.detail or "")
            return False
        if result.status == ORPHAN:
            counters["block_orphan"] += 1
            if source is not None:
                self.request_sync(source)
            return False
        if result.status == KNOWN:
            return False
        accepted = [block]
        for connected in result.connected:
            connected_block = ledger.block(connected.block_hash)
            if connected.accepted and connected.status != KNOWN and connected_block is not None:
                accepted.append(connected_block)
        if ctx.store is not None:
            for b in accepted:
                self._persist(b)
        # A reorg may also come from the pooled orphans this block connected.
        for outcome in (result, *result.connected):
            if outcome.status == "reorg":
                counters["reorgs"] += 1
                depth = max(counters["reorg_depth_max"], outcome.depth)
                counters["reorg_depth_max"] = depth
        counters["blocks_imported"] += len(accepted)
        if ctx.finished:
            self._documents.publish_status(full=True)  # the final status follows late blocks
        if relay:
            for b in accepted:
                ctx.publish("block", b.encode())
        return True

    def _persist(self, block: Block) -> None:
        """Store ``block`` after any ancestor a failed write left out, oldest first, so the
        store never holds a block without its parent (it loads after any failed write). A
        failed write is counted (``store:put_block``); the next block retries it."""
        ctx = self._ctx
        store = ctx.store
        assert store is not None
        missing = [block]
        parent = ctx.ledger.block(block.header.parent_hash)
        while parent is not None and parent.height > 0 and not store.has_block(parent.hash):
            missing.append(parent)
            parent = ctx.ledger.block(parent.header.parent_hash)
        try:
            for b in reversed(missing):
                store.put_block(b)
        except StoreError as exc:
            ctx.drop("store:put_block", str(exc))

    def handle_head(self, source: int, payload: bytes) -> HeadAnnouncement | None:
        """A peer's head announcement: sync when its chain wins the fork choice. Returns the
        announcement (its pose-graph summary is for the relay), ``None`` when refused."""
        ctx = self._ctx
        head = HeadAnnouncement.decode(payload)
        if head.chain_id != ctx.genesis.genesis_hash:
            ctx.drop("head:wrong_chain")
            return None
        ledger = ctx.ledger
        ours = ledger.head
        if ledger.block(head.head_hash) is None and (
            head.total_difficulty > ours.total_difficulty
            or (head.total_difficulty == ours.total_difficulty and head.head_hash < ours.hash)
        ):
            self.request_sync(source)
        return head

    def announce_head(self) -> None:
        """Publish our head and pose-graph summary on ``robot/<us>/head``."""
        ctx = self._ctx
        head = ctx.ledger.head
        announcement = HeadAnnouncement(
            ctx.genesis.genesis_hash,
            ctx.robot,
            head.height,
            head.hash,
            head.total_difficulty,
            pose_graph_summary(self._pose_graph),
        )
        ctx.publish("head", announcement.encode())

    def on_rendezvous(self, peer: int) -> None:
        """A robot came into range: share our head and mempool (mempool sync)."""
        ctx = self._ctx
        if ctx.finished:
            return
        self.announce_head()
        pending = ctx.ledger.mempool_transactions()[: ctx.config.max_mempool_push]
        for tx in pending:
            ctx.publish("tx", tx.encode())

    # -- sync --------------------------------------------------------------------------------------

    def request_sync(self, peer: int) -> None:
        """Ask ``peer`` for the blocks after our locator (one request in flight per peer)."""
        ctx = self._ctx
        if peer in self._sync_pending or ctx.finished:
            return
        self._sync_pending.add(peer)
        request = SyncRequest(ctx.genesis.genesis_hash, ctx.robot, ctx.ledger.locator())
        ctx.request(ctx.keys.robot(peer, "chain"), request.encode(), f"{SYNC_TAG}:{peer}")
        ctx.counters["sync_requests"] += 1

    def serve_sync(self, payload: bytes) -> list[bytes]:
        """Answer a ``SyncRequest`` on our ``chain`` queryable: one ``SyncReply`` (or none)."""
        ctx = self._ctx
        try:
            request = SyncRequest.decode(payload)
        except DecodeError as exc:
            ctx.drop("decode:sync_request", str(exc))
            return []
        if request.chain_id != ctx.genesis.genesis_hash:
            ctx.drop("query:wrong_chain")
            return []
        if request.requester != ctx.robot and not self._proximity.in_range(request.requester):
            ctx.drop("query:out_of_range")
            return []
        blocks = ctx.ledger.blocks_after_locator(request.locator, request.limit)
        return [encode_sync_reply(blocks)]

    def handle_sync_reply(self, peer: int, payload: bytes) -> None:
        """One reply of ``peer`` to our sync request: import its blocks, ask again on progress."""
        ctx = self._ctx
        try:
            blocks = decode_sync_reply(payload, ctx.genesis.max_block_txs, ctx.genesis.max_tx_bytes)
        except DecodeError as exc:
            ctx.drop("decode:sync_reply", str(exc))
            return
        progressed = False
        for block in blocks:
            progressed |= self.import_block(block, relay=False)
        if progressed and len(blocks) > 0:
            # More may follow: ask again from our new head.
            self._sync_pending.discard(peer)
            self.request_sync(peer)

    def sync_done(self, peer: int) -> None:
        """The reply stream of our request to ``peer`` ended (or timed out)."""
        self._sync_pending.discard(peer)
