"""Signals to ``bftslam swarm``'s own pid (``bftslam.swarm_signals``): every child is gone
within 10 s of the signal, whatever it is. The first SIGINT finishes and evaluates the run;
a second SIGINT or a SIGTERM aborts it; a SIGKILLed launcher takes its children with it.
Before: SIGTERM orphaned the recorder and every node; SIGINT to the pid hung with 9 children.
Real processes: the launcher's process tree is read from /proc (psutil)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

pytestmark = pytest.mark.integration

BUDGET_S = 10.0
SCENARIO = 'name = "three"\nn_robots = 3\ninitial_poses = []\n'


def start(tmp_path: Path) -> tuple[subprocess.Popen[bytes], list[psutil.Process]]:
    """A 3-robot swarm running its simulation; return it and its children."""
    scenario = tmp_path / "three.toml"
    scenario.write_text(SCENARIO)
    out = tmp_path / "run"
    launcher = subprocess.Popen(
        [sys.executable, "-m", "bftslam", "swarm", "--robots", "3", "--byzantine", "0",
         "--scenario", str(scenario), "--duration", "3000", "--speed", "10",
         "--no-dashboard", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    children: list[psutil.Process] = []
    while time.monotonic() < deadline:
        assert launcher.poll() is None, launcher.communicate()[1].decode()[-2000:]
        children = psutil.Process(launcher.pid).children(recursive=True)
        names = {" ".join(c.cmdline()[2:4]) for c in children if c.is_running()}
        if any(n.startswith("bftslam simulate") for n in names) and len(children) >= 6:
            break
        time.sleep(0.2)
    else:
        launcher.kill()
        pytest.fail("the swarm did not start its simulator in time")
    time.sleep(3.0)  # a few simulated seconds: blocks and statuses exist
    return launcher, children


def alive(children: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for child in children:
        try:
            if child.is_running() and child.status() != psutil.STATUS_ZOMBIE:
                out.append(child)
        except psutil.NoSuchProcess:
            pass
    return out


def gone_within(children: list[psutil.Process], since: float) -> float:
    """Seconds from ``since`` until no child is left; fails beyond the budget (and kills)."""
    while alive(children):
        if time.monotonic() - since > BUDGET_S + 5:
            left = alive(children)
            for child in left:
                child.kill()
            pytest.fail(f"children still running: {[' '.join(c.cmdline()[2:4]) for c in left]}")
        time.sleep(0.05)
    return time.monotonic() - since


def finish(launcher: subprocess.Popen[bytes]) -> tuple[int, str]:
    try:
        _, err = launcher.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        launcher.kill()
        _, err = launcher.communicate()
    return launcher.returncode, err.decode(errors="replace")


def test_a_first_sigint_finishes_and_evaluates_the_run(tmp_path: Path) -> None:
    launcher, children = start(tmp_path)
    sent = time.monotonic()
    launcher.send_signal(signal.SIGINT)
    took = gone_within(children, sent)
    code, err = finish(launcher)
    assert took <= BUDGET_S, took
    assert code == 0, err[-2000:]
    assert "interrupted" in err
    assert (tmp_path / "run" / "evaluation" / "summary.json").is_file()


@pytest.mark.parametrize("signals", [("SIGTERM",), ("SIGINT", "SIGINT")])
def test_sigterm_or_a_second_sigint_aborts(tmp_path: Path, signals: tuple[str, ...]) -> None:
    launcher, children = start(tmp_path)
    sent = time.monotonic()
    for name in signals:
        launcher.send_signal(getattr(signal, name))
        time.sleep(0.3)
    took = gone_within(children, sent)
    code, err = finish(launcher)
    assert took <= BUDGET_S, took
    assert code == 1, err[-2000:]
    assert "aborted" in err.strip().splitlines()[-1]
    assert not (tmp_path / "run" / "evaluation" / "summary.json").exists()


def test_a_killed_launcher_takes_its_children_with_it(tmp_path: Path) -> None:
    launcher, children = start(tmp_path)
    sent = time.monotonic()
    launcher.kill()
    launcher.wait()
    assert gone_within(children, sent) <= BUDGET_S
