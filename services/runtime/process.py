"""Process plumbing: what a node process needs (stop on SIGINT/SIGTERM, print at once, CPU pinning),
and :class:`Children`, how an orchestrator (the demo, the loop benchmark) runs node processes."""

from __future__ import annotations

import argparse
import contextlib
import os
import pathlib
import resource
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np

from services.bus._settings import LOOPBACK
from services.runtime._settings import (
    CPU_LATENCY_DEVICE,
    CPU_LATENCY_TARGET_US,
    LATENCY_BIN_NS,
    LATENCY_BINS,
    LATENCY_QUANTILES,
)

#: Root of the repository (children run from it, with it importable).
REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
#: Seconds a child gets to exit after SIGTERM before its process group is killed.
STOP_GRACE_S = 10.0
#: Polling interval of waits on a child's output (s).
POLL_S = 0.02
#: Python hands its GIL to a waiting thread only every switch interval (5 ms by default), so a Zenoh
#: callback arriving while the main thread computes may wait that long. A node takes another interval
#: (s) from this variable; measured with tests/benchmarks/bench_loop.py, 0.1 ms made no difference
#: that stood out of the noise, so the default stays the interpreter's.
ENV_SWITCH_INTERVAL = "EMPC_GIL_SWITCH_INTERVAL_S"


def tune_interpreter() -> float:
    """Apply ``$EMPC_GIL_SWITCH_INTERVAL_S`` if set; returns the switch interval in force (s)."""
    interval = os.environ.get(ENV_SWITCH_INTERVAL)
    if interval:
        sys.setswitchinterval(float(interval))
    return sys.getswitchinterval()


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, so a node undeclares its token and says goodbye."""
    stop = threading.Event()
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: stop.set())
    return stop


def printer() -> Callable[[str], None]:
    """Report lines flushed at once: an orchestrating process may be waiting for them."""

    def report(line: str) -> None:
        print(line, file=sys.stdout, flush=True)

    return report


def pin_to_cpu(cpu: int) -> None:
    """Run this process (every thread) on one CPU only."""
    os.sched_setaffinity(0, {cpu})


def add_process_arguments(group: argparse._ArgumentGroup) -> None:
    """``--cpu``, ``--rt-priority`` and ``--nice``: a loop node's process options (:func:`tune_process`)."""
    group.add_argument("--cpu", type=int, default=None, help="pin the process to this CPU")
    group.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="run under SCHED_FIFO at priority N (1-99), so that the loop preempts ordinary jobs",
    )
    group.add_argument(
        "--nice", type=int, default=None, metavar="N", help="set the process' nice value (negative: favoured)"
    )
    group.add_argument(
        "--no-cpu-latency-request",
        dest="cpu_latency_request",
        action="store_false",
        help=f"do not hold a {CPU_LATENCY_TARGET_US} µs CPU-latency request on {CPU_LATENCY_DEVICE} "
        "(held by default: idle CPUs then poll instead of halting, so wake-ups are fast)",
    )


def tune_process(args: argparse.Namespace, report: Callable[[str], None]) -> None:
    """Apply the options of :func:`add_process_arguments` and the GIL switch interval; before the Zenoh
    session opens, so that its threads inherit the scheduling policy.

    SCHED_FIFO threads run until they block, ahead of every ordinary thread: a node whose waits sleep
    is woken at once instead of after the other jobs' time slices. The kernel's real-time throttle
    (95 % of each second by default) still bounds a node that spins. Where the policy is refused the
    node says so and runs on as an ordinary process.
    """
    tune_interpreter()
    if args.cpu is not None:
        pin_to_cpu(args.cpu)
    if args.nice is not None:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, args.nice)
        except OSError as error:
            report(f"nice {args.nice} refused ({error}): running at {os.getpriority(os.PRIO_PROCESS, 0)}")
    if args.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except OSError as error:
            report(f"SCHED_FIFO priority {args.rt_priority} refused ({error}): running unprioritised")


def process_usage() -> tuple[float, int]:
    """CPU time (s) and context switches of this process so far, every thread included.

    Per period, they tell what the loop costs the machine: other jobs stretch a run's wall clock
    far more than they change these (a preemption adds a switch; evicted caches add CPU time).
    """
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime, usage.ru_nvcsw + usage.ru_nivcsw


class CpuLatencyRequest:
    """A Linux PM QoS CPU-latency request, in force while this object is open.

    Writing a 32-bit target (µs) to ``/dev/cpu_dma_latency`` asks every CPU to wake from idle
    within it, for as long as the file stays open; the kernel drops the request when it is closed,
    also when the process dies. With a target of 0 the idle CPUs poll: the cores of a loop node wake
    in well under a µs for the next message instead of paying a halt (on a VM, an exit to the host).
    Opening needs root (or the device's permissions); without them the request is not held, the
    reason is in :attr:`warning`, and the node runs on without it.
    """

    def __init__(
        self, target_us: int = CPU_LATENCY_TARGET_US, path: str | os.PathLike[str] = CPU_LATENCY_DEVICE
    ) -> None:
        self.target_us = target_us
        self.path = pathlib.Path(path)
        self.warning = ""
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def open(self) -> bool:
        """Make the request; returns whether it is held."""
        if self._fd is None:
            try:
                fd = os.open(self.path, os.O_WRONLY)
            except OSError as error:
                self.warning = self._why(error)
                return False
            try:
                os.write(fd, struct.pack("=i", self.target_us))
            except OSError as error:
                os.close(fd)
                self.warning = self._why(error)
                return False
            self._fd, self.warning = fd, ""
        return True

    def close(self) -> None:
        """Withdraw the request."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def _why(self, error: OSError) -> str:
        return (
            f"CPU-latency request of {self.target_us} µs not held ({self.path}: {error.strerror or error}); "
            "idle CPUs may halt between messages, which slows the loop"
        )

    def __enter__(self) -> CpuLatencyRequest:
        self.open()
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


@contextlib.contextmanager
def cpu_latency_request(
    args: argparse.Namespace, report: Callable[[str], None], path: str | os.PathLike[str] = CPU_LATENCY_DEVICE
) -> Iterator[CpuLatencyRequest]:
    """Around a node's run: the request unless ``--no-cpu-latency-request`` (:func:`add_process_arguments`);
    a refusal is reported in one line, and the node runs on without it."""
    request = CpuLatencyRequest(path=path)
    if args.cpu_latency_request and not request.open():
        report(f"warning: {request.warning}")
    try:
        yield request
    finally:
        request.close()


def read_cpu_latency_target(path: str | os.PathLike[str] = CPU_LATENCY_DEVICE) -> int:
    """The CPU-latency target in force (µs): the smallest of every process' request, or the default."""
    with open(path, "rb") as device:
        return struct.unpack("=i", device.read(4))[0]


class Children:
    """Child processes of an orchestrator (the demo, the benchmarks): each in its own process group,
    output to a log file, and every one stopped by :meth:`stop_all` (SIGTERM, then SIGKILL)."""

    def __init__(self, log_dir: pathlib.Path, grace_s: float = STOP_GRACE_S) -> None:
        self.log_dir = log_dir
        self.grace_s = grace_s
        self.children: dict[str, subprocess.Popen] = {}
        log_dir.mkdir(parents=True, exist_ok=True)

    def start(
        self, name: str, module: str, *args: str, env: dict[str, str] | None = None
    ) -> subprocess.Popen:
        """``python -m module ARGS`` with stdout and stderr in ``log_dir/<name>.log``."""
        log = self.log(name)
        with log.open("wb") as stream:
            child = subprocess.Popen(
                [sys.executable, "-m", module, *args],
                cwd=REPO_ROOT,
                env={**os.environ, "PYTHONPATH": str(REPO_ROOT), **(env or {})},
                stdout=stream,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        self.children[name] = child
        return child

    def log(self, name: str) -> pathlib.Path:
        return self.log_dir / f"{name}.log"

    def output(self, name: str) -> str:
        path = self.log(name)
        return path.read_text(errors="replace") if path.exists() else ""

    def wait_for_line(self, name: str, text: str, timeout: float) -> None:
        """Until ``text`` appears in the child's log; RuntimeError if it exits or the timeout passes."""
        deadline = time.monotonic() + timeout
        child = self.children[name]
        while text not in self.output(name):
            if child.poll() is not None:
                raise RuntimeError(
                    f"{name} exited with code {child.returncode}:\n{self.output(name)[-2000:]}"
                )
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"{name} did not print {text!r} within {timeout:g} s:\n{self.output(name)[-2000:]}"
                )
            time.sleep(POLL_S)

    def stop(self, name: str) -> int | None:
        """SIGTERM, wait, then SIGKILL the process group; returns the exit code."""
        child = self.children[name]
        if child.poll() is None:
            child.send_signal(signal.SIGTERM)
            try:
                child.wait(timeout=self.grace_s)
            except subprocess.TimeoutExpired:
                os.killpg(child.pid, signal.SIGKILL)
                child.wait(timeout=self.grace_s)
        return child.returncode

    def kill(self, name: str) -> None:
        """SIGKILL (a crash, for the fault tests)."""
        child = self.children[name]
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait(timeout=self.grace_s)

    def stop_all(self) -> None:
        for name in list(self.children):
            try:
                self.stop(name)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                pass


def free_port() -> int:
    """A TCP port on loopback that was free a moment ago (the rendezvous port of one session)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((LOOPBACK, 0))
        return sock.getsockname()[1]


class LatencyHistogram:
    """Latencies of a whole run, counted in bins of ``bin_ns``; the last bin holds every longer one.

    Adding one costs the same at any count, and so do the percentiles (a cumulative sum over the bins),
    so a node can report them in every status without stalling its loop: sorting the 10⁵ latencies of
    a window took about 6 ms, a dozen periods at 2 kHz.
    """

    def __init__(self, bin_ns: int = LATENCY_BIN_NS, n_bins: int = LATENCY_BINS) -> None:
        self.bin_ns = bin_ns
        self._last = n_bins - 1
        self._counts = np.zeros(n_bins, dtype=np.int64)
        self.count = 0
        self.max_ns = 0

    def add(self, latency_ns: int) -> None:
        """Count one latency (ns)."""
        i = latency_ns // self.bin_ns
        self._counts[i if i < self._last else self._last] += 1
        self.count += 1
        if latency_ns > self.max_ns:
            self.max_ns = latency_ns

    def percentiles(self) -> tuple[float | None, float | None]:
        """(p50, p99) in seconds, each the middle of its bin (the largest latency in the last bin);
        (None, None) before the first latency."""
        if not self.count:
            return None, None
        cumulative = np.cumsum(self._counts)
        values = []
        for q in LATENCY_QUANTILES:
            i = int(np.searchsorted(cumulative, q * self.count))
            values.append(self.max_ns * 1e-9 if i >= self._last else (i + 0.5) * self.bin_ns * 1e-9)
        return values[0], values[1]
