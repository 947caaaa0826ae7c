"""Contract benchmarks: incremental vs thesis-style reference, and replay throughput.

Both are single-threaded, so they are timed in CPU seconds of this process
(``time.process_time``): "on one core" whatever else the machine runs. Wall seconds are
reported beside them.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, TypeVar

from bftslam.commands.contract import read_proposals, replay
from bftslam.workloads import random_meetings
from contracts import ContractParams, LoopClosureContract

T = TypeVar("T")


def _best_of(work: Callable[[], T], repeats: int) -> tuple[float, T]:
    """The least CPU time of ``repeats`` calls of ``work`` and the last result."""
    best = float("inf")
    result: T | None = None
    for _ in range(repeats):
        start = time.process_time()
        result = work()
        best = min(best, time.process_time() - start)
    assert result is not None
    return best, result


def bench_incremental_vs_reference(n: int = 2000) -> dict[str, Any]:
    """Time both contracts on the same ``n`` proposals (64 robots, 50 scenes, 2 Byzantines)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from tests.contracts.reference_contract import ReferenceContract

    proposals = random_meetings(n, robots=64, scenes=50, seed=1, byzantine=frozenset({62, 63}))
    params = ContractParams()
    robots = list(range(64))

    def run_fast() -> LoopClosureContract:
        contract = LoopClosureContract(params, robots)
        for p in proposals:
            contract.propose(p)
        return contract

    def run_slow() -> ReferenceContract:
        contract = ReferenceContract(params, robots)
        for p in proposals:
            contract.propose(p)
        return contract

    # Best of several repeats (as timeit does): the incremental run lasts ~10 ms, so a single
    # timing mostly measures what else the machine is doing.
    fast_s, fast = _best_of(run_fast, 20)
    slow_s, slow = _best_of(run_slow, 3)
    agree = [r.status.value for r in fast.records] == [r.status for r in slow.records]
    return {
        "proposals": n,
        "incremental_s": fast_s,
        "reference_s": slow_s,
        "speedup": slow_s / fast_s,
        "outcomes_agree": agree,
        "triangles": len(fast.triangles),
    }


def bench_replay_throughput(
    n: int = 100_000, covariance: bool = True, engine: str = "auto"
) -> dict[str, Any]:
    """End-to-end ``contract replay`` (parse JSON lines + contract) over 64 robots, 50 scenes.

    100,000 meetings of 64 robots at 50 scenes is nearly every pair at every scene (capacity
    100,800): the densest case, with about 5 triangles closed per proposal. ``engine`` as
    ``contract replay --engine`` (``sequential`` is the node's one-proposal-at-a-time path).
    """
    proposals = random_meetings(n, robots=64, scenes=50, seed=2)
    if not covariance:
        proposals = [replace(p, covariance=None) for p in proposals]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "proposals.jsonl"
        path.write_text("".join(json.dumps(p.to_dict()) + "\n" for p in proposals))
        start, cpu_start = time.perf_counter(), time.process_time()
        result = replay(read_proposals(str(path)), ContractParams(), engine)
        json.dumps(result)
        elapsed = time.process_time() - cpu_start
        wall = time.perf_counter() - start
    validated = sum(1 for lc in result["loop_closures"] if lc["status"] == "validated")
    return {
        "proposals": n,
        "covariance": covariance,
        "engine": engine,
        "seconds": elapsed,
        "wall_seconds": wall,
        "per_second": n / elapsed,
        "per_wall_second": n / wall,
        "validated": validated,
        "triangles": len(result["triangles"]),
    }
