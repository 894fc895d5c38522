"""Logger throughput: bus messages per second into MCAP, and whether any were lost.

    .venv/bin/python -m tests.benchmarks.bench_logger [--quick] [--messages N] [--rate R]

First the codec: pydantic's compiled JSON serializer and parser (the bus codec) against the
standard ``json`` module over dicts, per message, for a measurement and a truth batch.

Then two measurements, each as a wall-clock rate and as messages per CPU-second of the recording
process (its capacity with a core to itself, which is what a loaded machine does not show):
- ``writer``: ``McapSessionWriter.write_received`` in one process, the logger's own cost per
  message (decode with the bus codec, sequence bookkeeping, MCAP chunking with zstd);
- ``zenoh``: a publisher process's measurements through loopback Zenoh into a separate
  ``serve logger`` process, then read back from the file: the rate at which the logger recorded
  them and the sequence gaps it saw. Target (issue 5): at least 50 000 messages/s without a gap.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import signal
import subprocess
import sys
import tempfile
import time

import zenoh

from services.bus import Measurement, Truth, decode, drive_key, encode, peer_config
from services.logger import McapSessionReader, McapSessionWriter
from tests.bus.processes import free_port

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
TARGET_RATE = 50_000
FULL_MESSAGES = 300_000
QUICK_MESSAGES = 20_000
CODEC_MESSAGES = 50_000
#: Bounds of every wait, in seconds.
READY_TIMEOUT_S = 20.0
MATCH_TIMEOUT_S = 10.0
STOP_TIMEOUT_S = 30.0
TOPIC = drive_key("bench", "measurement")


def _payloads(count: int) -> list[bytes]:
    return [encode(Measurement(seq=k, t=k * 1e-4, theta_e=0.1 * k, omega_m=209.4, i_dq=(0.0, 1.5)))
            for k in range(count)]


def _per_message_us(action, count: int) -> float:
    start = time.perf_counter()
    for _ in range(count):
        action()
    return (time.perf_counter() - start) / count * 1e6


def bench_codec(count: int) -> dict:
    """µs per message of the bus codec and of ``json`` over dicts, encode and decode."""
    truth_steps = 10
    examples = {
        "measurement": Measurement(seq=1, t=0.1, theta_e=1.0, omega_m=209.4, i_dq=(0.0, 1.5)),
        "truth": Truth(seq=1, t=[0.1] * truth_steps, theta_e=[1.0] * truth_steps,
                       omega_m=[209.4] * truth_steps, tau_m=[0.1] * truth_steps,
                       i_abc=[(1.0, -0.5, -0.5)] * truth_steps, i_dq=[(0.0, 1.5)] * truth_steps),
    }
    results = {}
    for name, message in examples.items():
        model, data = type(message), encode(message)
        results[name] = {
            "bytes": len(data),
            "codec_encode_us": _per_message_us(lambda m=message: encode(m), count),
            "json_encode_us": _per_message_us(lambda m=message: json.dumps(m.model_dump()).encode(), count),
            "codec_decode_us": _per_message_us(lambda d=data, m=model: decode(d, m), count),
            # model_construct: json's dicts turned into models without any validation, its best case.
            "json_decode_us": _per_message_us(lambda d=data, m=model: m.model_construct(**json.loads(d)),
                                              count),
        }
    return results


def bench_writer(folder: pathlib.Path, count: int) -> dict:
    payloads = _payloads(count)
    start, cpu_start = time.perf_counter(), time.process_time()
    with McapSessionWriter(folder / "writer.mcap") as writer:
        for data in payloads:
            writer.write_received(TOPIC, data)
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    return {"messages": count, "rate": count / elapsed, "rate_per_cpu_s": count / cpu,
            "missing": writer.sequences.missing}


def _wait_ready(process: subprocess.Popen, log: pathlib.Path) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while "recording" not in log.read_text():
        if process.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"logger did not start: {log.read_text()}")
        time.sleep(0.05)


def bench_zenoh(folder: pathlib.Path, count: int, rate: float | None) -> dict:
    """Publish ``count`` messages (paced at ``rate``/s, or as fast as possible) to a logger process."""
    port = free_port()
    out, log = folder / "zenoh.mcap", folder / "logger.log"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    with log.open("wb") as stdout:
        logger = subprocess.Popen(
            [sys.executable, "-m", "services.logger", "serve", "logger", "--out", str(out),
             "--zenoh-port", str(port)],
            cwd=REPO_ROOT, env=env, stdout=stdout, stderr=subprocess.STDOUT, start_new_session=True,
        )
    try:
        _wait_ready(logger, log)
        payloads = _payloads(count)
        with zenoh.open(peer_config(port)) as session:
            publisher = session.declare_publisher(TOPIC, congestion_control=zenoh.CongestionControl.BLOCK)
            deadline = time.monotonic() + MATCH_TIMEOUT_S
            while not publisher.matching_status.matching:
                if time.monotonic() > deadline:
                    raise RuntimeError("the logger never subscribed")
                time.sleep(0.01)
            start = time.perf_counter()
            for k, data in enumerate(payloads):
                if rate is not None:
                    while time.perf_counter() - start < k / rate:
                        pass
                publisher.put(data)
            publish_rate = count / (time.perf_counter() - start)
            # Let the last messages arrive before stopping the logger.
            time.sleep(1.0)
        cpu_before = _children_cpu()
        logger.send_signal(signal.SIGTERM)
        logger.wait(timeout=STOP_TIMEOUT_S)
        logger_cpu = _children_cpu() - cpu_before
    finally:
        if logger.poll() is None:
            os.killpg(logger.pid, signal.SIGKILL)
            logger.wait()
    reader = McapSessionReader(out)
    times = [logged.log_time for logged in reader.messages()]
    recorded = len(times)
    span = (times[-1] - times[0]) / 1e9 if recorded > 1 else float("nan")
    gaps = reader.recorded_gaps().get(TOPIC, {})
    return {"messages": count, "recorded": recorded, "publish_rate": publish_rate,
            "record_rate": recorded / span if span > 0 else float("nan"),
            "logger_rate_per_cpu_s": recorded / logger_cpu if logger_cpu > 0 else float("nan"),
            "missing": count - recorded, "gaps_seen_by_logger": gaps.get("missing", 0)}


def _children_cpu() -> float:
    """CPU seconds (user + system) of the children waited for so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run(count: int, rate: float | None = None) -> dict:
    """Codec, writer and live-path results for ``count`` messages, with the target verdict."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp)
        results = {"codec_per_message": bench_codec(min(count, CODEC_MESSAGES)),
                   "writer": bench_writer(folder, count), "zenoh": bench_zenoh(folder, count, rate)}
    print(json.dumps(results, indent=2))
    zenoh_result = results["zenoh"]
    # The target is the live path; the writer alone is the logger's share of that cost.
    results["meets_target"] = (zenoh_result["missing"] == 0 and zenoh_result["gaps_seen_by_logger"] == 0
                               and zenoh_result["record_rate"] >= TARGET_RATE)
    print(f"logger: {'meets' if results['meets_target'] else 'misses'} the target of {TARGET_RATE} "
          "messages/s without a gap")
    return results


def main(quick: bool = False) -> dict:
    """The run_all / smoke-test convention."""
    return run(QUICK_MESSAGES if quick else FULL_MESSAGES)


def cli(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_MESSAGES} messages: a smoke test")
    parser.add_argument("--messages", type=int, default=None)
    parser.add_argument("--rate", type=float, default=None,
                        help="pace the publisher at this many messages/s (default: as fast as it can)")
    args = parser.parse_args(argv)
    count = args.messages or (QUICK_MESSAGES if args.quick else FULL_MESSAGES)
    results = run(count, args.rate)
    return 0 if results["meets_target"] or args.quick else 1


if __name__ == "__main__":
    sys.exit(cli())
