"""Exit codes of the installed command, as a user's shell sees them (real subprocesses).

0 on success, 2 for usage errors (argparse's, bad flag values, unreadable or invalid input
files), 1 for runtime failures (no router answers, an endpoint in use, a wait that times out,
a swarm child that dies); every error is one line ``bftslam: error: ...`` without a traceback.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from bftslam import cli
from bftslam.swarm import free_port
from node import crypto
from node.genesis import make_dev_genesis, save_genesis

pytestmark = pytest.mark.integration


def bftslam(*argv: str, cwd: Path | None = None, timeout: float = 120) -> tuple[int, str, str]:
    proc = subprocess.run(
        [sys.executable, "-m", "bftslam", *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
    )
    return proc.returncode, proc.stdout, proc.stderr


def one_error_line(err: str, *fragments: str) -> None:
    lines = err.strip().splitlines()
    assert "Traceback" not in err, err
    assert lines[-1].startswith("bftslam: error: "), err
    assert [line for line in lines if line.startswith("bftslam: error")] == lines[-1:], err
    for fragment in fragments:
        assert fragment in lines[-1], err


@pytest.fixture
def node_files(tmp_path: Path) -> dict[str, Path]:
    """A 3-robot dev genesis and robot 0's key."""
    genesis = tmp_path / "genesis.json"
    save_genesis(genesis, make_dev_genesis(3, swarm="codes"))
    key = tmp_path / "robot0.json"
    crypto.save_key_file(key, crypto.make_key_file(0, crypto.dev_key(0), insecure_dev_key=True))
    return {"genesis": genesis, "key": key, "dir": tmp_path}


@pytest.fixture
def router() -> Iterator[str]:
    """A real ``bftslam router`` on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "bftslam", "router", "--listen", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # "router <zid> listening on ..." once it listens
        assert "listening" in line, line + (proc.stderr.read() if proc.stderr else "")
        yield endpoint
    finally:
        proc.terminate()
        proc.wait(30)


def test_success_is_0(tmp_path: Path) -> None:
    code, out, err = bftslam("keygen", "--robot", "3", "--out", str(tmp_path / "k.json"))
    assert code == 0 and "robot 3: public key" in out, err


@pytest.mark.parametrize(
    "case",
    ["unknown flag", "not an integer", "bad value", "missing file", "invalid file"],
)
def test_usage_errors_are_2(tmp_path: Path, case: str) -> None:
    garbage = tmp_path / "proposals.jsonl"
    garbage.write_text('{"scene": "s1", "sender": 1}\n')
    argv, fragment = {
        "unknown flag": (["swarm", "--no-such-flag"], "unrecognized arguments"),
        "not an integer": (["swarm", "--robots", "eight"], "invalid int value"),
        "bad value": (["keygen", "--robot", "70000", "--out", "k.json"], "--robot must be"),
        "missing file": (["contract", "replay", "nope.jsonl"], "nope.jsonl: cannot read"),
        "invalid file": (["contract", "replay", str(garbage)], "line 1"),
    }[case]
    code, _, err = bftslam(*argv, cwd=tmp_path)
    assert code == 2, err
    assert fragment in err, err
    assert "Traceback" not in err, err


def test_a_node_without_a_router_is_1(node_files: dict[str, Path]) -> None:
    """Valid files, valid flags: the failure is the missing router's, not the user's input."""
    f = node_files
    code, _, err = bftslam(
        *("node", "--id", "0", "--genesis", str(f["genesis"]), "--key", str(f["key"])),
        *("--data", str(f["dir"] / "node0"), "--zenoh-mode", "client"),
        *("--connect", f"tcp/127.0.0.1:{free_port()}"),
    )
    assert code == 1, err
    one_error_line(err, "cannot open zenoh session")


def test_a_router_on_a_port_in_use_is_1() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code, _, err = bftslam("router", "--listen", f"tcp/127.0.0.1:{port}")
    assert code == 1, err
    one_error_line(err, "cannot open zenoh session", str(port))


def test_a_wait_that_times_out_is_1(router: str, tmp_path: Path) -> None:
    """``simulate --wait-for-nodes``: the router answers, but no node ever comes up."""
    genesis, keys = tmp_path / "genesis.json", tmp_path / "keys"
    made = bftslam(
        *("genesis", "--robots", "3", "--swarm", "codes", "--out", str(genesis)),
        *("--keys-dir", str(keys)),
    )
    assert made[0] == 0, made[2]
    start = time.monotonic()
    code, _, err = bftslam(
        *("simulate", "--swarm", "codes", "--wait-for-nodes", "1", "--speed", "0"),
        *("--genesis", str(genesis), "--key", str(keys / "simulator.json")),
        *("--zenoh-mode", "client", "--connect", router),
    )
    assert code == 1, err
    one_error_line(err, "robot 0's node did not come up within 1 s")
    assert time.monotonic() - start < 60


def test_a_swarm_whose_recorder_dies_is_1(tmp_path: Path) -> None:
    """A real child failure inside ``bftslam swarm``: the recorder cannot write its file (a
    directory is in the way), exits, and the launcher stops the run with exit code 1."""
    scenario = tmp_path / "three.toml"
    scenario.write_text('name = "three"\nn_robots = 3\ninitial_poses = []\n')
    out = tmp_path / "run"
    (out / "run.mcap").mkdir(parents=True)
    code, _, err = bftslam(
        *("swarm", "--robots", "3", "--byzantine", "0", "--scenario", str(scenario)),
        *("--duration", "60", "--no-dashboard", "--out", str(out)),
        timeout=300,
    )
    assert code == 1, err
    one_error_line(err, "recorder")  # it exited, or never subscribed (see logs/recorder.log)
    assert "run.mcap: cannot write" in (out / "logs" / "recorder.log").read_text()


def test_swarm_options_that_cannot_run_are_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The launcher's ``SwarmOptionsError`` (here from its fault schedule check) is a usage
    error at the command line, raised before anything starts (in process: nothing to spawn)."""
    faults = tmp_path / "faults.toml"
    faults.write_text(
        '[[fault]]\nt = 10.0\naction = "partition"\ngroups = [[0, 1, 2, 3], [4, 5, 6, 7]]\n'
    )
    out = tmp_path / "out"
    argv = ["swarm", "--faults", str(faults), "--no-proximity-filter", "--no-dashboard"]
    assert cli.main([*argv, "--out", str(out)]) == 2
    one_error_line(capsys.readouterr().err, str(faults), "--no-proximity-filter")
    assert not out.exists()
