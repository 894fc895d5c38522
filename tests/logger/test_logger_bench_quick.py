"""Smoke test of tests/benchmarks/bench_logger.py: its quick mode runs and loses nothing.

The rate itself is the benchmark's to report (README); here only that no message is lost at a
paced rate well below it, so the test holds on a loaded CI machine.
"""

from __future__ import annotations

from tests.benchmarks.bench_logger import QUICK_MESSAGES, bench_writer, bench_zenoh

#: Messages/s of the paced publisher in the smoke test.
SMOKE_RATE = 10_000


def test_quick_benchmark_records_every_message(tmp_path):
    writer = bench_writer(tmp_path, QUICK_MESSAGES)
    assert writer["missing"] == 0 and writer["rate"] > 0
    zenoh = bench_zenoh(tmp_path, QUICK_MESSAGES, SMOKE_RATE)
    assert zenoh["recorded"] == QUICK_MESSAGES
    assert zenoh["missing"] == 0 and zenoh["gaps_seen_by_logger"] == 0
