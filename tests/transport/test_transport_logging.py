"""Zenoh's own log follows ``RUST_LOG`` in every process that opens a session (here the real
``bftslam router``), and stays quiet below errors without it."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from bftslam.swarm import free_port

pytestmark = pytest.mark.integration

ZENOH_LINE = re.compile(r"\b(TRACE|DEBUG|INFO|WARN|ERROR)\b.*\bzenoh(::\w+)*:")


def router_output_until_ready(rust_log: str | None) -> list[str]:
    """The router's stdout lines up to and including its ``listening`` line, then stop it."""
    env = {k: v for k, v in os.environ.items() if k != "RUST_LOG"}
    env["NO_COLOR"] = "1"
    if rust_log is not None:
        env["RUST_LOG"] = rust_log
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "bftslam", "router", "--listen", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    lines: list[str] = []
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip("\n"))
            if "listening on" in line:
                break
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
    assert any("listening on" in line for line in lines), (lines, err)
    return lines


def test_rust_log_debug_shows_zenoh_log_lines():
    lines = router_output_until_ready("debug")
    zenoh_lines = [line for line in lines if ZENOH_LINE.search(line)]
    assert any(" DEBUG " in line for line in zenoh_lines), lines
    assert any("zenoh::net::runtime" in line for line in zenoh_lines), lines


def test_without_rust_log_only_errors_would_show():
    lines = router_output_until_ready(None)
    assert [line for line in lines if ZENOH_LINE.search(line)] == [], lines
