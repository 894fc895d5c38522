"""Smoke run of the drive benchmark, so that it cannot rot between benchmark runs."""

from __future__ import annotations

from tests.benchmarks.bench_pmsm_speed import QUICK_S, main


def test_quick_benchmark_runs_and_reports() -> None:
    out = main(quick=True)
    assert out["simulated_s"] == QUICK_S
    assert out["wall_s"] > 0.0 and out["ratio_to_target"] > 0.0
