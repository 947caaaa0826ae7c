"""Zenoh access control with a real router (``bftslam.zenoh_access``): a client without
credentials cannot connect; an authenticated client's put outside its rules is dropped by the
router (the subscriber never sees it) while an authorised one goes through; queries and the
matching listeners the launcher waits on still work under ``default_permission = "deny"``."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from bftslam.swarm import free_port
from bftslam.zenoh_access import AccessFiles, access_control, write_access
from node.transport.zenoh_adapter import TransportError, ZenohSettings, ZenohTransport

pytestmark = pytest.mark.integration

P = "bftslam/acl"
DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"


@pytest.fixture(scope="module")
def router(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[AccessFiles, str]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    files = write_access(tmp_path_factory.mktemp("acl") / "zenoh", "acl", 3, [endpoint], [endpoint])
    cmd = [sys.executable, "-m", "bftslam", "router", "--config", str(files.router_config)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    try:
        yield files, endpoint
    finally:
        proc.terminate()
        proc.wait(20)


def session(files: AccessFiles, identity: str) -> ZenohTransport:
    deadline = time.monotonic() + 20
    while True:
        try:
            return ZenohTransport(ZenohSettings(config_file=str(files.client_config(identity))))
        except TransportError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_the_router_refuses_what_an_identity_may_not_publish(router) -> None:
    files, _ = router
    observer = session(files, "dashboard")
    robot0, sim, recorder = (session(files, n) for n in ("robot0", "simulator", "recorder"))
    seen: list[bytes] = []
    observer.subscribe(f"{P}/**", lambda key, payload: seen.append(payload))
    try:
        assert sim.wait_for_subscribers(f"{P}/clock", 10.0)  # matching works under "deny"
        assert robot0.wait_for_subscribers(f"{P}/robot/0/tx", 10.0)
        puts = [
            (robot0, f"{P}/robot/0/tx", b"robot0 on its own tx"),
            (robot0, f"{P}/robot/0/status", b"robot0 on its own status"),
            (robot0, f"{P}/clock", b"robot0 forging the clock"),
            (robot0, f"{P}/control", b"robot0 forging finish"),
            (robot0, f"{P}/proximity", b"robot0 forging proximity"),
            (robot0, f"{P}/robot/0/sensor", b"robot0 forging its own sensor"),
            (robot0, f"{P}/robot/1/tx", b"robot0 as robot 1"),
            (robot0, f"{P}/groundtruth", b"robot0 forging ground truth"),
            (sim, f"{P}/clock", b"simulator clock"),
            (sim, f"{P}/robot/2/sensor", b"simulator sensor of robot 2"),
            (sim, f"{P}/robot/2/block", b"simulator as robot 2"),
            (recorder, f"{P}/robot/0/tx", b"recorder publishing"),
            (recorder, f"{P}/control", b"recorder forging finish"),
        ]
        for publisher, key, payload in puts:
            publisher.publish(key, payload)
        deadline = time.monotonic() + 5
        while len(seen) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # anything refused would have arrived by now
        assert sorted(seen) == sorted(
            [
                b"robot0 on its own tx",
                b"robot0 on its own status",
                b"simulator clock",
                b"simulator sensor of robot 2",
            ]
        )
    finally:
        for t in (observer, robot0, sim, recorder):
            t.close()


def test_queries_reach_only_the_queryables_an_identity_may_serve(router) -> None:
    files, _ = router
    robot0, robot1, dashboard = (session(files, n) for n in ("robot0", "robot1", "dashboard"))
    try:
        robot0.serve(f"{P}/robot/0/state", lambda q: (q.reply(b"robot0 state"), q.finish()))
        robot1.serve(f"{P}/robot/0/chain", lambda q: (q.reply(b"robot1 as robot0"), q.finish()))
        assert dashboard.wait_for_queryables(f"{P}/robot/0/state", 10.0)
        for key in ("state", "chain"):
            replies: list[bytes] = []
            done = threading.Event()
            dashboard.request(
                f"{P}/robot/0/{key}",
                b"",
                lambda k, p, out=replies: out.append(p),
                done.set,
                timeout_s=3.0,
            )
            assert done.wait(10)
            assert replies == ([b"robot0 state"] if key == "state" else [])
    finally:
        for t in (robot0, robot1, dashboard):
            t.close()


def test_without_credentials_or_with_a_wrong_password_nobody_connects(router, tmp_path) -> None:
    files, endpoint = router
    with pytest.raises(TransportError, match="Unable to connect"):
        ZenohTransport(ZenohSettings(mode="client", connect=(endpoint,)))
    config = json.loads(files.client_config("robot0").read_text())
    config["transport"]["auth"]["usrpwd"]["password"] = "guessed"
    wrong = tmp_path / "wrong.json5"
    wrong.write_text(json.dumps(config))
    with pytest.raises(TransportError, match="Unable to connect"):
        ZenohTransport(ZenohSettings(config_file=str(wrong)))


def test_credentials_are_fresh_private_files(tmp_path) -> None:
    a = write_access(tmp_path / "a", "acl", 3, ["tcp/127.0.0.1:1"], ["tcp/127.0.0.1:1"])
    b = write_access(tmp_path / "b", "acl", 3, ["tcp/127.0.0.1:1"], ["tcp/127.0.0.1:1"])
    assert (tmp_path / "a").stat().st_mode & 0o777 == 0o700
    for path in (tmp_path / "a").iterdir():
        assert path.stat().st_mode & 0o777 == 0o600, path
    assert (tmp_path / "a" / "users.txt").read_text() != (tmp_path / "b" / "users.txt").read_text()
    assert a.robot_config(2).name == "robot2.json5" and b.router_config.exists()


def test_the_shipped_example_is_the_generators_output() -> None:
    example = json.loads(
        "\n".join(
            line
            for line in (DEPLOY / "acl-example.json5").read_text().splitlines()
            if not line.lstrip().startswith("//")
        )
    )
    assert example == {"access_control": access_control("swarm", 3)}
