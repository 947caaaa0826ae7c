"""The Zenoh configurations of deploy/zenoh/: zenoh accepts each, and the TLS pair connects."""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from bftslam.swarm import free_port
from node.transport.zenoh_adapter import TransportError, ZenohSettings, ZenohTransport

pytestmark = pytest.mark.integration

ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
CONFIGS = sorted(ZENOH.glob("*.json5"))


def test_every_service_config_is_there() -> None:
    names = {p.name for p in CONFIGS}
    assert {"router.json5", "node-client.json5", "node-peer.json5"} <= names
    assert {"router-tls.json5", "node-tls.json5"} <= names


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_zenoh_accepts_the_config(path: Path) -> None:
    config = ZenohSettings(config_file=str(path)).to_config()
    assert config.get_json("scouting/multicast/enabled") == "false"


def test_tls_router_and_client_talk(tmp_path: Path) -> None:
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    certs = tmp_path / "tls"
    subprocess.run([ZENOH / "make-dev-certs.sh", certs, "localhost"], check=True)
    port = free_port()
    for name in ("router-tls.json5", "node-tls.json5"):
        text = (ZENOH / name).read_text().replace("/etc/bftslam/tls", str(certs))
        (tmp_path / name).write_text(text.replace("tls/0.0.0.0:7447", f"tls/127.0.0.1:{port}"))
    router = subprocess.Popen(
        [sys.executable, "-m", "bftslam", "router", "--config", str(tmp_path / "router-tls.json5")]
    )
    endpoint = f"tls/localhost:{port}"
    client = ZenohSettings(connect=(endpoint,), config_file=str(tmp_path / "node-tls.json5"))
    try:
        deadline = time.monotonic() + 15
        while True:
            try:
                sub = ZenohTransport(client)
                break
            except TransportError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        got = threading.Event()
        sub.subscribe("bftslam/tls/**", lambda key, payload: got.set())
        with ZenohTransport(client) as pub:
            assert pub.wait_for_subscribers("bftslam/tls/x", 10)
            pub.publish("bftslam/tls/x", b"hello")
            assert got.wait(10)
        sub.close()
        # Without the CA (and a client certificate) the router refuses the session.
        with pytest.raises(TransportError, match="cannot open zenoh session"):
            ZenohTransport(ZenohSettings(mode="client", connect=(endpoint,)))
    finally:
        router.terminate()
        router.wait(20)
