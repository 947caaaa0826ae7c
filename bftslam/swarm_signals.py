"""How ``bftslam swarm`` answers signals to its own pid, and how it stops its children.

The children run in their own sessions (a terminal's Ctrl-C reaches only the launcher), so the
launcher must stop them itself:

- the first SIGINT finishes the run: the simulator stops, the nodes are told to ``finish`` and
  get a few seconds for their final maps, every child is stopped, and the recording is evaluated;
- a second SIGINT, or a SIGTERM at any time, aborts: every child is stopped at once (SIGKILL
  after a short grace), nothing is evaluated, and the launcher exits with an error.

Either way every child is gone within ``STOP_BUDGET_S`` of the signal. The handlers only set
events (``RunSignals``); the launcher's loops poll them, so no exception ever lands in the
middle of a cleanup. Each child also asks for ``PR_SET_PDEATHSIG`` = SIGKILL on Linux as it
starts (``die_with_parent``, run by ``python -m bftslam`` when ``PARENT_ENV`` names its parent):
if the launcher itself is killed (SIGKILL), its children die with it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType
from typing import Any

STOP_BUDGET_S = 10.0
"""Wall seconds from a signal to the last child gone."""
INTERRUPT_SIM_S = 1.5
"""After the first SIGINT: the simulator's grace to stop."""
INTERRUPT_FINAL_S = 3.0
"""After the first SIGINT: how long the nodes get for their final maps and statuses."""

_PR_SET_PDEATHSIG = 1
PARENT_ENV = "BFTSLAM_DIE_WITH_PARENT"
"""Environment variable of a supervised child: the launcher's pid."""


class RunSignals:
    """SIGINT / SIGTERM received by the launcher: ``finish`` (first SIGINT) and ``abort``
    (second SIGINT or SIGTERM; it sets ``finish`` too). ``at`` is when the first arrived."""

    def __init__(self) -> None:
        self.finish = threading.Event()
        self.abort = threading.Event()
        self.at: float | None = None
        self.names: list[str] = []
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.at is None:
            self.at = time.monotonic()
        self.names.append(signal.Signals(signum).name)
        if signum == signal.SIGINT and not self.finish.is_set():
            self.finish.set()
        else:
            self.abort.set()
            self.finish.set()

    def deadline(self) -> float | None:
        """``monotonic()`` by which every child must be gone (``None``: no signal yet)."""
        return None if self.at is None else self.at + STOP_BUDGET_S

    def install(self) -> None:
        """Install the handlers (main thread only; elsewhere nothing is installed)."""
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._previous[s] = signal.signal(s, self._handler)

    def restore(self) -> None:
        """Put the previous handlers back."""
        for s, old in self._previous.items():
            signal.signal(s, old)
        self._previous.clear()


def die_with_parent(parent: str | None) -> None:
    """In a child whose launcher's pid is ``parent`` (``PARENT_ENV``): be SIGKILLed when the
    launcher dies (Linux ``prctl``; a no-op elsewhere), and exit now if it already has."""
    if not parent or not parent.isdigit() or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != int(parent):  # the launcher died before the request took hold
        os._exit(1)


def stop_processes(
    processes: Sequence[tuple[subprocess.Popen[bytes], int]],
    grace_s: float,
    abort: threading.Event | None = None,
) -> None:
    """Send each process its signal at once, wait up to ``grace_s`` for them all (less if
    ``abort`` is set meanwhile: then at most 1 s), then SIGKILL and reap whatever is left."""
    start = time.monotonic()
    for process, signum in processes:
        if process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                process.send_signal(signum)
    deadline = start + grace_s
    while any(p.poll() is None for p, _ in processes):
        now = time.monotonic()
        if abort is not None and abort.is_set():
            deadline = min(deadline, max(start, now) + 1.0)
        if now >= deadline:
            break
        time.sleep(0.05)
    for process, _ in processes:
        if process.poll() is None:
            process.kill()
        process.wait()
