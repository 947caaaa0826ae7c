"""The ledger micro-benchmark runs and reports its numbers (no timing assertions)."""

from __future__ import annotations

from bftslam.bench_ledger import bench_signature_verification


def test_bench_signature_verification_reports() -> None:
    out = bench_signature_verification(n_blocks=20, n_robots=4)
    assert set(out) == {
        "n",
        "message_bytes",
        "blocks_per_s",
        "raw_verifies_per_s",
        "ratio",
        "repeat_blocks_per_s",
    }
    assert out["n"] == 20 and out["blocks_per_s"] > 0 and out["ratio"] > 0
