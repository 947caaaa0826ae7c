"""A loopback Zenoh client session for the integration tests, retried until the router it
connects to is up (``bftslam.swarm.free_port`` gives the router a port)."""

from __future__ import annotations

import time

from node.transport.zenoh_adapter import TransportError, ZenohSettings, ZenohTransport


def open_client(endpoint: str, timeout_s: float) -> ZenohTransport:
    """A client session on ``endpoint``, retried every 0.1 s for up to ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return ZenohTransport(ZenohSettings(mode="client", connect=(endpoint,)))
        except TransportError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
