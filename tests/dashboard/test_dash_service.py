"""The live feed (on the in-memory bus, no Zenoh) and the ``bftslam dashboard`` command's errors."""

import json
import time

import pytest

from bftslam import cli
from dashboard.canonical import MAX_CHAIN_BLOCKS
from dashboard.chain_sync import ChainSync
from dashboard.read_model import ReadModel
from dashboard.service import LiveFeed
from node.documents import RunInfo
from node.keys import Keys
from node.messages import ProximityGraph, encode_message
from node.transport.memory import MemoryBus
from node.wire import HeadAnnouncement

KEYS = Keys("lab")
RUN = RunInfo(swarm="lab", robots=4, byzantine=(3,), attack="constant")


def _wait(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_live_feed_ingests_on_its_own_thread_and_closes_the_transport():
    bus = MemoryBus()
    model = ReadModel("lab")
    feed_side, publisher = bus.endpoint(), bus.endpoint()
    closed = []
    feed_side.close = lambda: closed.append(True)  # observe the close
    with LiveFeed(feed_side, KEYS, model, chain_sync=False):
        publisher.publish(
            KEYS.swarm_topic("proximity"), encode_message(ProximityGraph(1.5, ((0, 1),)))
        )
        publisher.publish(KEYS.swarm_topic("run"), json.dumps(RUN.to_json()).encode())
        publisher.publish("bftslam/other/run", b"{}")  # another swarm: not subscribed
        bus.deliver()
        assert _wait(lambda: model.messages == 2)
    assert closed == [True]
    assert model.proximity().edges == ((0, 1),)
    assert model.run() == RUN


def _pump(bus, predicate, timeout_s=20.0):
    """Deliver the bus from this thread until ``predicate()`` (the feed runs on its own)."""
    return _wait(lambda: bus.deliver() >= 0 and predicate(), timeout_s)


def test_live_feed_fetches_every_nodes_canonical_chain_from_its_queryable(dense_run):
    result, _ = dense_run
    keys = Keys(result.genesis.swarm)
    bus = MemoryBus()
    nodes_side = bus.endpoint()
    for robot, runtime in result.nodes.items():

        def answer(query, runtime=runtime):
            for reply in runtime.handle_query(query.key, query.payload):
                query.reply(reply)
            query.finish()

        nodes_side.serve(keys.robot(robot, "chain"), answer)
    model = ReadModel(keys.swarm)
    sync = ChainSync(model, keys, min_interval_s=0.0)
    heads = {r: rt.ledger.head for r, rt in result.nodes.items()}
    with LiveFeed(bus.endpoint(), keys, model, chain_sync=sync):
        for robot, head in heads.items():
            ann = HeadAnnouncement(
                result.genesis.genesis_hash, robot, head.height, head.hash, head.total_difficulty
            )
            nodes_side.publish(keys.robot(robot, "head"), ann.encode())

        def synced():
            tips = {r: model.blocks(r, head.height, 1).blocks for r, head in heads.items()}
            return all(t and t[0].hash == heads[r].hash.hex() for r, t in tips.items())

        assert _pump(bus, synced), sync.stats
    assert max(h.height for h in heads.values()) > 64  # it took more than one reply
    for robot, runtime in result.nodes.items():
        page = model.blocks(robot, 0, 1000)
        canonical = [h.hex() for h in runtime.ledger.canonical_hashes()]
        assert page.source == "chain"
        assert [b.hash for b in page.blocks] == canonical[-len(page.blocks) :]
        assert len(page.blocks) == min(MAX_CHAIN_BLOCKS, len(canonical) - 1)
        assert model.node(robot).chain_blocks == len(page.blocks)
    assert sync.stats["bad_replies"] == 0 and model.drops() == {}
    # one request per reply of at most 64 blocks: no request without a reason
    assert sync.stats["requests"] <= sum(h.height // 64 + 1 for h in heads.values())


def test_a_full_queue_counts_drops_instead_of_blocking():
    model = ReadModel("lab")
    feed = LiveFeed(MemoryBus().endpoint(), KEYS, model, queue_size=2)
    for _ in range(5):  # not started: nothing drains the queue
        feed.on_sample(KEYS.swarm_topic("clock"), b"{}")
    assert model.drops() == {"queue_full": 3}


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["dashboard"], "--swarm is required"),
        (["dashboard", "--swarm", "a b"], "invalid swarm id"),
        (["dashboard", "--swarm", "lab"], "give --connect"),
        (["dashboard", "--mcap", "/nonexistent/run.mcap"], "no such recording"),
        (["dashboard", "--swarm", "lab", "--port", "0"], "--port must be"),
    ],
)
def test_command_errors_are_one_line(argv, message, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("bftslam: error: ") and message in err
    assert err.count("\n") == 1


def test_command_rejects_a_file_that_is_not_mcap(tmp_path, capsys):
    bad = tmp_path / "run.mcap"
    bad.write_bytes(b"hello")
    assert cli.main(["dashboard", "--mcap", str(bad)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
