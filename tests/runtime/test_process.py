"""The latency histogram both loop nodes report their percentiles from."""

from __future__ import annotations

import time

import numpy as np

from services.runtime.process import LatencyHistogram, process_usage


def test_percentiles_match_numpy_to_one_bin() -> None:
    rng = np.random.default_rng(0)
    latencies = rng.gamma(4.0, 60_000.0, 20_000).astype(int)  # ns: around 240 µs with a long tail
    histogram = LatencyHistogram(bin_ns=1000, n_bins=50_000)
    for value in latencies:
        histogram.add(int(value))
    p50, p99 = histogram.percentiles()
    expected = np.percentile(latencies, [50, 99]) * 1e-9
    assert abs(p50 - expected[0]) <= 1e-6 and abs(p99 - expected[1]) <= 1e-6


def test_latencies_past_the_last_bin_report_the_largest() -> None:
    histogram = LatencyHistogram(bin_ns=1000, n_bins=10)
    for value in (500, 20_000, 30_000, 40_000):
        histogram.add(value)
    # three of four in the overflow bin: both quantiles fall there
    assert histogram.percentiles() == (40e-6, 40e-6)


def test_no_latency_yet_gives_none() -> None:
    assert LatencyHistogram().percentiles() == (None, None)


def test_process_usage_counts_cpu_time_and_switches() -> None:
    cpu_before, switches_before = process_usage()
    deadline = time.process_time() + 0.05
    while time.process_time() < deadline:  # 50 ms of CPU
        pass
    time.sleep(0.01)  # blocks: at least one voluntary switch
    cpu_after, switches_after = process_usage()
    assert cpu_after - cpu_before >= 0.04
    assert switches_after > switches_before
