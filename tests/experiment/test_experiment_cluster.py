"""``bftslam experiment --cluster``: the same suite on a real two-worker Dask cluster on loopback
(a scheduler and two worker processes started here) gives the local pool's results, but for
the timing columns."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("distributed")

pytestmark = pytest.mark.integration

TIMING_COLUMNS = ("sim_wall_s", "wall_s", "cpu_s")

# The demo start closes triangles within seconds, so short runs already hold validated and
# refused loop closures, reputations and maps to compare.
SUITE = """
name = "cluster-test"
description = "demo start, 0 and 2 Byzantine robots, two modes"
seeds = 1

[[study]]
name = "byzantine"
scenario = "demo"
duration_s = 90.0
byzantine = [0, 2]
attacks = ["constant:9", "random:9"]
modes = ["unsecured", "secured"]
"""


def _start(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(argv, stdout=log.open("wb"), stderr=subprocess.STDOUT)


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[str]:
    """A scheduler on a free loopback port and two one-thread worker processes."""
    from distributed import Client

    address_file = tmp_path / "scheduler.json"
    common = ["--no-dashboard", "--host", "127.0.0.1"]
    processes = [
        _start(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_scheduler",
                "--port",
                "0",
                "--scheduler-file",
                str(address_file),
                *common,
            ],
            tmp_path / "scheduler.log",
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not address_file.exists() or not address_file.read_text().strip():
            assert processes[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.2)
        address = json.loads(address_file.read_text())["address"]
        for i in range(2):
            processes.append(
                _start(
                    [
                        sys.executable,
                        "-m",
                        "distributed.cli.dask_worker",
                        address,
                        "--nthreads",
                        "1",
                        "--no-nanny",
                        *common,
                    ],
                    tmp_path / f"worker{i}.log",
                )
            )
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            try:
                process.wait(30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def experiment(suite: Path, out: Path, *flags: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "bftslam", "experiment", str(suite), "--out", str(out), *flags],
        capture_output=True,
        text=True,
        timeout=1200,
        env={**os.environ, "COLUMNS": "200"},  # the progress line untruncated
    )


def rows_without_timings(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        for column in TIMING_COLUMNS:
            assert float(row.pop(column)) > 0 or column == "cpu_s"
    return rows


def test_cluster_results_equal_the_local_pools(tmp_path: Path, cluster: str) -> None:
    suite = tmp_path / "suite.toml"
    suite.write_text(SUITE)
    local = experiment(suite, tmp_path / "local", "--jobs", "2")
    assert local.returncode == 0, local.stderr[-2000:]
    remote = experiment(suite, tmp_path / "cluster", "--cluster", cluster)
    assert remote.returncode == 0, remote.stderr[-2000:]
    assert "2 workers, 2 threads" in " ".join(remote.stderr.split())

    local_rows = rows_without_timings(tmp_path / "local" / "results.csv")
    assert local_rows == rows_without_timings(tmp_path / "cluster" / "results.csv")
    assert len(local_rows) == 2 * 3 and all(not row["error"] for row in local_rows)
    assert any(int(row["validated"]) > 0 for row in local_rows)
    attacked = [row for row in local_rows if row["byzantine"] == "2"]
    assert attacked and all(int(row["byzantine_validated"]) == 0 for row in attacked)
    summaries = sorted((tmp_path / "local" / "runs").glob("*/summary.json"))
    assert len(summaries) == 3
    for path in summaries:
        twin = tmp_path / "cluster" / path.relative_to(tmp_path / "local")
        assert path.read_bytes() == twin.read_bytes(), path.parent.name


def test_no_scheduler_is_one_line_and_jobs_do_not_mix(tmp_path: Path) -> None:
    from bftslam.swarm import free_port

    suite = tmp_path / "suite.toml"
    suite.write_text(SUITE)
    address = f"tcp://127.0.0.1:{free_port()}"
    missing = experiment(suite, tmp_path / "a", "--cluster", address)
    assert missing.returncode == 2
    assert missing.stderr.startswith(f"bftslam: error: no Dask scheduler answered at {address}")
    assert missing.stderr.count("\n") == 1
    both = experiment(suite, tmp_path / "b", "--cluster", address, "--jobs", "2")
    assert both.returncode == 2 and "--jobs sizes the local pool" in both.stderr
