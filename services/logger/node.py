"""The Zenoh logger node: records every message under ``empc/**`` to MCAP."""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

import zenoh

from services.bus import ALL_KEYS, open_session
from services.logger._settings import REPORT_PERIOD_S, TICK_S
from services.logger.writer import McapSessionWriter


def progress_line(writer: McapSessionWriter, elapsed: float) -> str:
    """One line a person can read: what was recorded, what was lost."""
    rate = writer.message_count / elapsed if elapsed > 0 else 0.0
    return (
        f"logger: {writer.message_count} messages ({rate:.0f}/s) on {len(writer.sequences.topics)} topics, "
        f"{writer.sequences.missing} missing, {writer.invalid_count} invalid, file {writer.paths[-1]}"
    )


def run_logger(
    writer: McapSessionWriter,
    config: zenoh.Config,
    stop: threading.Event,
    report: Callable[[str], None],
    report_period: float = REPORT_PERIOD_S,
) -> None:
    """Record until ``stop`` is set, then close ``writer``.

    Samples are written from Zenoh's callback thread under a lock; this thread only drives the
    writer's clocks (chunk flush, time rotation) and the progress reports.
    """
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        with lock:
            writer.write_received(str(sample.key_expr), data)

    started = time.monotonic()
    next_report = started + report_period
    try:
        with open_session(config) as session:
            subscriber = session.declare_subscriber(ALL_KEYS, on_sample)
            report(f"logger: recording {ALL_KEYS} to {writer.paths[-1]}")
            while not stop.wait(TICK_S):
                with lock:
                    writer.tick()
                if time.monotonic() >= next_report:
                    report(progress_line(writer, time.monotonic() - started))
                    next_report += report_period
            subscriber.undeclare()
    finally:
        with lock:
            writer.close()
    report(progress_line(writer, time.monotonic() - started))
    for topic, counts in writer.sequences.summary().items():
        if counts["missing"] or counts["duplicates"] or counts["restarts"]:
            report(f"logger: {topic}: {counts}")


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, so the node closes its file properly."""
    stop = threading.Event()
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: stop.set())
    return stop


def printer(stream: TextIO = sys.stdout) -> Callable[[str], None]:
    """Report lines printed at once: another process may be waiting for them."""

    def report(line: str) -> None:
        print(line, file=stream, flush=True)

    return report

