"""The pieces behind the chain views: the canonical tail, the fork log, the sync scheduler and
trajectory thinning (no run needed)."""

import pytest

from dashboard.canonical import BrokenReply, CanonicalChain
from dashboard.chain_sync import ChainSync
from dashboard.documents import BlockDoc
from dashboard.forks import ForkLog
from dashboard.map_view import thin
from dashboard.read_model import ReadModel
from node.keys import Keys
from node.wire import HeadAnnouncement, SyncRequest

KEYS = Keys("lab")
CHAIN_ID = bytes(range(32))


def _hash(height: int, branch: str) -> str:
    return f"{branch}{height:063x}"


def _chain(first: int, last: int, branch: str = "a", fork_at: int | None = None) -> list[BlockDoc]:
    """Blocks ``first..last`` of ``branch``; below ``fork_at`` they are on branch ``a``."""

    def h(height: int) -> str:
        if height == 0:
            return "0" * 64
        return _hash(height, branch if fork_at is None or height >= fork_at else "a")

    return [
        BlockDoc(
            hash=h(height),
            height=height,
            parent_hash=h(height - 1),
            timestamp_ms=height * 5000,
            signer=height % 3,
            difficulty=2,
            tx_root="00" * 32,
            state_root="00" * 32,
            signature="",
            transactions=[],
        )
        for height in range(first, last + 1)
    ]


def test_canonical_tail_extends_trims_and_follows_a_reorg():
    chain = CanonicalChain(capacity=5)
    assert chain.merge(_chain(1, 3)) == 3
    assert chain.merge(_chain(4, 8)) == 5
    assert [b.height for b in chain.blocks(0, 100)] == [4, 5, 6, 7, 8]  # the last 5 kept
    assert chain.by_height(3) is None and chain.by_height(8).hash == _hash(8, "a")
    assert chain.merge(_chain(6, 9)) == 1  # an overlapping reply adds only what is new
    assert chain.merge(_chain(7, 10, "b", fork_at=7)) == 4  # reorg from height 7
    assert [b.hash[0] for b in chain.blocks(0, 100)] == ["a", "b", "b", "b", "b"]  # 6..10
    assert chain.tip.hash == _hash(10, "b") and _hash(8, "a") not in chain
    assert chain.merge(_chain(50, 52)) == 3  # no common parent: a new tail
    assert [b.height for b in chain.blocks(0, 100)] == [50, 51, 52]
    assert [b.height for b in chain.blocks(51, 1)] == [51]
    with pytest.raises(BrokenReply):
        chain.merge([*_chain(53, 54), *_chain(56, 57)])
    assert chain.tip.height == 52  # a broken reply changes nothing


def test_canonical_locator_is_newest_first_and_exponential():
    chain = CanonicalChain(capacity=100)
    chain.merge(_chain(1, 40))
    heights = [int(h[1:], 16) for h in chain.locator(64)]
    assert heights == [40, 39, 38, 36, 32, 24, 8, 1]
    assert len(chain.locator(3)) == 3 and chain.locator(3)[0] == _hash(40, "a")
    assert CanonicalChain().locator(64) == []


def test_fork_log_counts_heights_with_several_blocks_and_stays_bounded():
    log = ForkLog(max_heights=3, max_per_height=2)
    for height, block_hash in [(1, "x"), (1, "x"), (2, "y"), (2, "z"), (2, "w"), (3, "p")]:
        log.add(height, block_hash, signer=0)
    assert log.count == 1 and log.forks(10) == [(2, (("y", 0), ("z", 0)))]
    log.add(4, "q", 1)  # evicts height 1
    log.add(4, "r", 2)
    assert log.count == 2 and [h for h, _ in log.forks(10)] == [4, 2]
    log.add(0, "old", 0)  # below everything tracked: ignored
    assert log.count == 2


@pytest.mark.parametrize(("n", "k"), [(0, 5), (3, 5), (5, 5), (6, 5), (1000, 2), (1001, 300)])
def test_thin_keeps_first_and_last_and_at_most_k(n, k):
    rows = list(range(n))
    out = thin(rows, k)
    assert len(out) == min(n, k)
    assert out == sorted(set(out))
    if n:
        assert out[0] == 0 and out[-1] == n - 1


def _announce(model: ReadModel, robot: int, height: int, head_hash: bytes) -> None:
    ann = HeadAnnouncement(CHAIN_ID, robot, height, head_hash, height)
    model.ingest(KEYS.robot(robot, "head"), ann.encode())


def test_chain_sync_asks_on_head_change_one_at_a_time_and_backs_off():
    model = ReadModel("lab")
    sync = ChainSync(model, KEYS, min_interval_s=1.0, max_backoff_s=4.0, timeout_s=2.0)
    assert sync.due(0.0) == []  # no head announced yet
    _announce(model, 3, 5, bytes.fromhex(_hash(5, "a")))
    [request] = sync.due(0.0)
    assert request.robot == 3 and request.key == KEYS.robot(3, "chain")
    decoded = SyncRequest.decode(request.payload)
    assert decoded.chain_id == CHAIN_ID and decoded.requester == 3 and decoded.locator == ()
    assert sync.due(0.5) == []  # in flight
    sync.on_done(3, 1.0)  # nothing came back: back off 1 s, then 2 s
    assert sync.due(1.5) == []
    assert len(sync.due(2.0)) == 1
    sync.on_done(3, 2.0)
    assert sync.due(3.5) == []
    assert len(sync.due(4.0)) == 1
    model.merge_chain(3, _chain(1, 5))  # as a reply would
    sync.on_done(3, 4.0)
    assert sync.due(10.0) == []  # the announced head is held: nothing to ask
    _announce(model, 3, 6, bytes.fromhex(_hash(6, "a")))
    [request] = sync.due(10.0)
    assert SyncRequest.decode(request.payload).locator[0] == bytes.fromhex(_hash(5, "a"))


def test_chain_sync_expires_a_request_whose_end_was_lost_and_counts_bad_replies():
    model = ReadModel("lab")
    sync = ChainSync(model, KEYS, min_interval_s=0.5, timeout_s=1.0)
    _announce(model, 1, 2, bytes(32))
    assert len(sync.due(0.0)) == 1
    assert sync.due(1.9) == []
    assert sync.due(2.5) == [] and sync.stats["expired"] == 1  # a failure: back off
    assert len(sync.due(3.0)) == 1
    sync.on_reply(1, b"not a sync reply")
    assert sync.stats["bad_replies"] == 1 and model.drops() == {"chain:bad_reply": 1}
