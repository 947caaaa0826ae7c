"""The recorder: decoding and MCAP layout (direct callbacks), and ``bftslam record`` end to end."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from test_transport_zenoh import WAIT_S, endpoint

from bftslam.recorder import Recorder
from node import messages
from node.errors import DecodeError
from node.transport.zenoh_adapter import ZenohSettings, ZenohTransport, run_router
from runfiles.recording import payloads as payload_module
from runfiles.recording import read_run

P = "bftslam/lab"


def fake_wire(topic: str, payload: bytes) -> dict[str, Any]:
    if payload.startswith(b"\xff"):
        raise DecodeError("bad magic")
    return {"hex": payload.hex()}


def test_recorder_decodes_and_counts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(payload_module, "binary_to_json", fake_wire)
    out = tmp_path / "run.mcap"
    rec = Recorder("lab", out)
    rec.start()
    tick = messages.encode_message(messages.ClockTick(t=2.5, speed=1.0))
    rec.on_sample(f"{P}/clock", tick)
    rec.on_sample(f"{P}/robot/3/tx", b"\x01\x02")
    rec.on_sample(f"{P}/robot/3/block", b"\xff\x00")
    rec.on_sample(f"{P}/robot/3/status", b"{not json")
    rec.on_sample(f"{P}/robot/3/estimate", b"[1, 2]")
    rec.on_sample(f"{P}/proximity", b'{"t": NaN}')
    rec.on_sample(f"{P}/robot/3/bogus", b"?")
    summary = rec.stop()
    assert rec.stop() is summary
    assert (summary.messages, summary.dropped, summary.channels) == (7, 0, 7)
    assert summary.undecodable == {
        "decode_error": 1,
        "bad_json": 2,
        "not_object": 1,
        "unknown_topic": 1,
    }
    assert "recorded 7 messages" in summary.line() and "\n" not in summary.line()
    items = {topic: (t, m) for topic, t, m in read_run(out)}
    assert items[f"{P}/clock"][1] == json.loads(tick)
    assert items[f"{P}/robot/3/tx"][1] == {"hex": "0102"}
    assert items[f"{P}/robot/3/block"][1]["undecodable"] == "decode_error"
    assert items[f"{P}/robot/3/block"][1]["hex"] == "ff00"
    assert items[f"{P}/robot/3/status"][1]["undecodable"] == "bad_json"
    with out.open("rb") as f:
        reader = make_reader(f)
        summ = reader.get_summary()
        assert summ is not None
        assert {c.topic for c in summ.channels.values()} == set(items)
        assert all(c.message_encoding == "json" for c in summ.channels.values())
        schemas = {s.name: json.loads(s.data) for s in summ.schemas.values()}
        assert "bftslam.clock" in schemas and "bftslam.tx" in schemas
        assert all(s.encoding == "jsonschema" for s in summ.schemas.values())
        for _schema, channel, message in reader.iter_messages():
            if channel.topic == f"{P}/clock":
                assert message.publish_time == 2_500_000_000
                assert message.log_time > 1_600_000_000 * 10**9


def test_recorder_without_wire_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def missing(topic: str, payload: bytes) -> dict[str, Any]:
        raise ImportError("No module named 'node.wire'")

    monkeypatch.setattr(payload_module, "binary_to_json", missing)
    rec = Recorder("lab", tmp_path / "r.mcap")
    rec.start()
    rec.on_sample(f"{P}/robot/1/head", b"\x00")
    assert rec.stop().undecodable == {"no_decoder": 1}


def test_queue_full_drops_without_blocking(tmp_path: Path) -> None:
    rec = Recorder("lab", tmp_path / "r.mcap", queue_size=1)
    # not started: nothing drains the queue
    rec.on_sample(f"{P}/clock", b"{}")
    rec.on_sample(f"{P}/clock", b"{}")
    assert rec.dropped == 1


@pytest.mark.integration
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_record_command_until_signal(tmp_path: Path, signum: int) -> None:
    ep = endpoint()
    stop = threading.Event()
    ready = threading.Event()
    router = threading.Thread(
        target=run_router, args=([ep], stop), kwargs={"on_ready": lambda zid: ready.set()}
    )
    router.start()
    out = tmp_path / "run.mcap"
    proc: subprocess.Popen[str] | None = None
    try:
        assert ready.wait(WAIT_S)
        argv = [sys.executable, "-m", "bftslam", "record", "--out", str(out), "--swarm", "lab"]
        proc = subprocess.Popen(
            [*argv, "--connect", ep],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        assert proc.stdout is not None
        assert proc.stdout.readline().startswith("recording bftslam/lab/**")
        with (
            ZenohTransport(ZenohSettings(mode="client", connect=(ep,))) as pub,
            ZenohTransport(ZenohSettings(mode="client", connect=(ep,))) as witness,
        ):
            seen = threading.Event()
            count = [0]

            def on_sample(key: str, payload: bytes) -> None:
                count[0] += 1
                if count[0] == 5:
                    seen.set()

            witness.subscribe(f"{P}/clock", on_sample)
            assert pub.wait_for_subscribers(f"{P}/clock", WAIT_S)
            for i in range(5):
                tick = messages.ClockTick(t=float(i), speed=1.0)
                pub.publish(f"{P}/clock", messages.encode_message(tick))
            assert seen.wait(WAIT_S)  # the router forwarded them
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=WAIT_S)
        assert proc.returncode == 0, stderr
        assert "recorded" in stdout and "dropped 0" in stdout
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        stop.set()
        router.join(WAIT_S)
    items = list(read_run(out))  # a finished file: summary present
    assert items and all(topic == f"{P}/clock" for topic, _, _ in items)
    assert [m["t"] for _, _, m in items] == [float(i) for i in range(len(items))]
