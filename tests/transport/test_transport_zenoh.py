"""ZenohTransport over real Zenoh sessions on loopback (explicit endpoints, no multicast)."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from bftslam.swarm import free_port
from node.errors import NodeError
from node.transport.base import IncomingQuery, Transport
from node.transport.zenoh_adapter import (
    TransportError,
    ZenohConfigError,
    ZenohSettings,
    ZenohTransport,
    run_router,
)

pytestmark = pytest.mark.integration

WAIT_S = 5.0


def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def peers() -> Iterator[tuple[ZenohTransport, ZenohTransport]]:
    """Two peers: ``a`` listens, ``b`` connects to it."""
    ep = endpoint()
    a = ZenohTransport(ZenohSettings(mode="peer", listen=(ep,)))
    b = ZenohTransport(ZenohSettings(mode="peer", connect=(ep,)))
    try:
        yield a, b
    finally:
        b.close()
        a.close()


def test_is_a_transport(peers: tuple[ZenohTransport, ZenohTransport]) -> None:
    a, _ = peers
    transport: Transport = a
    assert transport is a


def test_pub_sub_between_two_sessions(peers: tuple[ZenohTransport, ZenohTransport]) -> None:
    a, b = peers
    got: list[tuple[str, bytes]] = []
    two = threading.Event()

    def on_sample(key: str, payload: bytes) -> None:
        got.append((key, payload))
        if len(got) == 2:
            two.set()

    b.subscribe("bftslam/t/robot/*/tx", on_sample)
    assert a.wait_for_subscribers("bftslam/t/robot/1/tx", WAIT_S)
    a.publish("bftslam/t/robot/1/tx", b"\x00\x01binary")
    a.publish("bftslam/t/robot/1/tx", b"")
    assert two.wait(WAIT_S)
    assert got == [("bftslam/t/robot/1/tx", b"\x00\x01binary"), ("bftslam/t/robot/1/tx", b"")]


def test_callback_exception_is_contained(peers: tuple[ZenohTransport, ZenohTransport]) -> None:
    a, b = peers
    second = threading.Event()

    def on_sample(key: str, payload: bytes) -> None:
        if payload == b"boom":
            raise RuntimeError("handler bug")
        second.set()

    b.subscribe("x/**", on_sample)
    assert a.wait_for_subscribers("x/y", WAIT_S)
    a.publish("x/y", b"boom")
    a.publish("x/y", b"ok")
    assert second.wait(WAIT_S)
    assert b.stats["callback_errors"] == 1


def test_queryable_replies_from_another_thread(
    peers: tuple[ZenohTransport, ZenohTransport],
) -> None:
    a, b = peers
    held: list[IncomingQuery] = []
    callback_returned = threading.Event()
    key = "bftslam/t/robot/2/chain"

    def on_query(query: IncomingQuery) -> None:
        held.append(query)  # hand over to the "runtime"; reply later
        callback_returned.set()

    a.serve("bftslam/t/robot/2/*", on_query)
    assert b.wait_for_queryables(key, WAIT_S)
    replies: list[tuple[str, bytes]] = []
    done = threading.Event()
    b.request(key, b"locator", lambda k, p: replies.append((k, p)), done.set, timeout_s=WAIT_S)
    assert callback_returned.wait(WAIT_S)
    assert not done.is_set()

    def runtime() -> None:
        query = held[0]
        assert (query.key, query.payload) == (key, b"locator")
        query.reply(b"block-1")
        query.reply(b"block-2")  # same key: not consolidated away
        query.finish()
        query.finish()  # idempotent
        query.reply(b"late")  # ignored after finish

    worker = threading.Thread(target=runtime)
    worker.start()
    worker.join(WAIT_S)
    assert done.wait(WAIT_S)
    assert replies == [(key, b"block-1"), (key, b"block-2")]


def test_request_timeout_calls_on_done(peers: tuple[ZenohTransport, ZenohTransport]) -> None:
    a, b = peers
    held: list[IncomingQuery] = []
    a.serve("silent/*", held.append)  # never replies, never finishes
    assert b.wait_for_queryables("silent/1", WAIT_S)
    done = threading.Event()
    replies: list[bytes] = []
    b.request("silent/1", b"", lambda k, p: replies.append(p), done.set, timeout_s=0.3)
    assert done.wait(WAIT_S)
    assert replies == []  # the timeout arrives as an error reply, counted, not passed on
    for query in held:
        query.finish()


def test_request_without_queryable_and_on_close(
    peers: tuple[ZenohTransport, ZenohTransport],
) -> None:
    a, b = peers
    nobody = threading.Event()
    b.request("nobody/home", b"", lambda k, p: None, nobody.set, timeout_s=WAIT_S)
    assert nobody.wait(WAIT_S)
    held: list[IncomingQuery] = []
    a.serve("pending/*", held.append)
    assert b.wait_for_queryables("pending/1", WAIT_S)
    pending = threading.Event()
    b.request("pending/1", b"", lambda k, p: None, pending.set, timeout_s=30.0)
    b.close()
    assert pending.wait(WAIT_S)
    with pytest.raises(TransportError, match="closed"):
        b.publish("x/y", b"")
    b.close()
    for query in held:
        query.finish()


def test_router_relays_between_two_clients() -> None:
    ep = endpoint()
    stop = threading.Event()
    ready = threading.Event()
    router = threading.Thread(
        target=run_router, args=([ep], stop), kwargs={"on_ready": lambda zid: ready.set()}
    )
    router.start()
    try:
        assert ready.wait(WAIT_S)
        with (
            ZenohTransport(ZenohSettings(mode="client", connect=(ep,))) as c1,
            ZenohTransport(ZenohSettings(mode="client", connect=(ep,))) as c2,
        ):
            got = threading.Event()
            c2.subscribe("bftslam/t/clock", lambda k, p: got.set() if p == b"tick" else None)
            c2.serve("bftslam/t/robot/0/state", lambda q: (q.reply(b"state"), q.finish()))
            assert c1.wait_for_subscribers("bftslam/t/clock", WAIT_S)
            c1.publish("bftslam/t/clock", b"tick")
            assert got.wait(WAIT_S)
            assert c1.wait_for_queryables("bftslam/t/robot/0/state", WAIT_S)
            replies: list[bytes] = []
            done = threading.Event()
            c1.request("bftslam/t/robot/0/state", b"", lambda k, p: replies.append(p), done.set)
            assert done.wait(WAIT_S)
            assert replies == [b"state"]
    finally:
        stop.set()
        router.join(WAIT_S)
    assert not router.is_alive()


def test_client_without_router_fails_in_one_line() -> None:
    with pytest.raises(TransportError) as info:
        ZenohTransport(ZenohSettings(mode="client", connect=(endpoint(),)))
    assert "\n" not in str(info.value) and "cannot open zenoh session" in str(info.value)


def test_config_file(tmp_path: Path) -> None:
    ep = endpoint()
    good = tmp_path / "zenoh.json5"
    good.write_text(f'{{ mode: "peer", listen: {{ endpoints: ["{ep}"] }} }}\n')
    settings = ZenohSettings(config_file=str(good))
    config = settings.to_config()
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert ep in config.get_json("listen/endpoints")
    with ZenohTransport(settings) as t:
        assert t.zid()
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: peer ")
    for path, text in ((bad, "invalid zenoh config"), (tmp_path / "nope.json5", "not found")):
        with pytest.raises(ZenohConfigError) as info:
            ZenohTransport(ZenohSettings(config_file=str(path)))
        message = str(info.value)
        assert isinstance(info.value, NodeError)
        assert message.startswith(str(path)) and text in message and "\n" not in message
    with pytest.raises(ZenohConfigError, match="invalid zenoh setting"):
        ZenohSettings(listen=("bogus",)).to_config()
    with pytest.raises(ZenohConfigError, match="mode"):
        ZenohSettings(mode="banana")  # type: ignore[arg-type]
