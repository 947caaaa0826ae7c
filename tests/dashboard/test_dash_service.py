"""The live feed (on the in-memory bus, no Zenoh) and the ``bftslam dashboard`` command's errors."""

import json
import time

import pytest

from bftslam import cli
from dashboard.read_model import ReadModel
from dashboard.service import LiveFeed
from node.keys import Keys
from node.messages import ProximityGraph, encode_message
from node.transport.memory import MemoryBus

KEYS = Keys("lab")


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
    with LiveFeed(feed_side, KEYS, model):
        publisher.publish(
            KEYS.swarm_topic("proximity"), encode_message(ProximityGraph(1.5, ((0, 1),)))
        )
        publisher.publish(KEYS.swarm_topic("run"), json.dumps({"type": "run"}).encode())
        publisher.publish("bftslam/other/run", b"{}")  # another swarm: not subscribed
        bus.deliver()
        assert _wait(lambda: model.messages == 2)
    assert closed == [True]
    assert model.proximity().edges == ((0, 1),)
    assert model.run() == {"type": "run"}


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
