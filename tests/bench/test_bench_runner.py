"""``make bench``'s runner: each measurement's lines as it ends, every figure in one JSON file,
and the node sampler's CPU and RSS of real child processes (no timing assertions)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from bftslam import bench
from bftslam.bench import BenchOptions, Line, Measured, NodeSampler


def test_lines_print_as_each_measurement_ends_and_the_json_keeps_them(
    tmp_path: Path, monkeypatch
) -> None:
    printed: list[str] = []
    seen_before_second: list[str] = []

    def first(opts: BenchOptions) -> Measured:
        """First one."""
        return Measured({"x": 1}, [Line("alpha", "1 unit", ">= 1", True)])

    def second(opts: BenchOptions) -> Measured:
        """Second one."""
        seen_before_second.extend(printed)
        assert json.loads((tmp_path / "b.json").read_text())["measurements"]["first"]
        raise RuntimeError("broken")

    def third(opts: BenchOptions) -> Measured:
        """Third one."""
        return Measured({"y": 2.5}, [Line("gamma", "2.5", "<= 2", False)])

    monkeypatch.setattr(
        bench, "MEASUREMENTS", [("first", first), ("second", second), ("third", third)]
    )
    document = bench.run(BenchOptions(), tmp_path / "b.json", echo=printed.append)
    assert any("alpha: 1 unit  (target >= 1)  [met]" in text for text in seen_before_second)
    assert any("gamma: 2.5  (target <= 2)  [MISSED]" in text for text in printed)
    assert printed[-1].endswith("1 target(s) missed: ['gamma']")
    on_disk = json.loads((tmp_path / "b.json").read_text())
    assert on_disk == json.loads(json.dumps(document, default=str))
    assert on_disk["measurements"]["second"]["figures"] == {"error": "RuntimeError: broken"}
    assert on_disk["measurements"]["third"]["figures"] == {"y": 2.5}
    assert on_disk["measurements"]["first"]["lines"][0]["met"] is True


def test_scale_and_suite_flags_choose_the_measurements() -> None:
    names = lambda opts, only=None: [n for n, _ in bench.selected(opts, only)]  # noqa: E731
    default = names(BenchOptions())
    assert "swarm_8" in default and "thesis_suite" in default and "swarm_32" not in default
    assert {"swarm_16", "swarm_32"} <= set(names(BenchOptions(scale=True)))
    assert "thesis_suite" not in names(BenchOptions(skip_suite=True))
    assert names(BenchOptions(), ["swarm_32", "pgo"]) == ["pgo", "swarm_32"]


def test_node_sampler_reads_cpu_and_rss_of_node_children() -> None:
    # burns 0.5 s of CPU, then idles while the sampler reads the total
    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.5: pass\n"
    burn += "time.sleep(1.5)"
    with NodeSampler(period_s=0.1) as sampler:
        node = subprocess.Popen([sys.executable, "-c", burn, "node", "--id", "3"])
        other = subprocess.Popen([sys.executable, "-c", burn])
        node.wait()
        other.wait()
    assert list(sampler.cpu_s) == [node.pid]
    assert 0.5 <= sampler.cpu_s[node.pid] <= 1.5
    assert 1 << 20 < sampler.rss_bytes[node.pid] < 1 << 30
