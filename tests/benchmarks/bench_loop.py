"""The closed loop over Zenoh between separate processes (issue 5, "Targets").

    .venv/bin/python -m tests.benchmarks.bench_loop            # lockstep 5 s, realtime 60 s per variant
    .venv/bin/python -m tests.benchmarks.bench_loop --quick    # lockstep 0.5 s, realtime 2 s per variant
    .venv/bin/python -m tests.benchmarks.bench_loop --quick --lockstep-only   # no realtime runs

- **lockstep**: closed-loop periods per second of wall clock, emulator and runtime in two processes
  (target ≥ 5000/s), with and without the truth channel, over Zenoh's low-latency transport, without
  the CPU-latency request, with both nodes' callbacks on Zenoh's receiving thread (direct), under
  SCHED_FIFO (alone and with the low-latency transport), and with each node pinned to a CPU of its
  own (alone and with the low-latency transport).
  The emulator reports where its wall clock went: waiting for the command (bus + runtime) or
  simulating the drive (services.plants.PMSMDrive.step), so the rate the bus and runtime alone would
  allow (periods / wait time) is reported beside the real one.
- **bus alone**, beside the lockstep runs: a ping-pong between two processes over Zenoh, the ceiling of
  lockstep on this stack. Each peer opens its session, holds the CPU-latency request and declares its
  publisher and subscriber as the nodes do, with the nodes' options (in one row each peer pinned to
  the CPU of its node); the ping publishes a measurement
  (encoded with the bus codec) from the callback of the command answering the last one, as the
  emulator's lockstep period does; the echo decodes each one and answers with a command, as the runtime
  does. Neither has physics or a controller, so the round trips per second bound the periods per second.
  A tighter bound adds to each round trip the cheapest drive step of the lockstep rows (mean per period)
  and the controller's median answer (services.runtime.controller, timed in the benchmark's process).
- **realtime** at T_s = 0.5 ms (2 kHz): the fraction of periods whose command missed its deadline
  (one period after the measurement; target ≤ 0.1 %) and the p99 measurement-to-command latency seen
  by the emulator (target < 300 µs), for each variant of VARIANTS: express publishers, busy-wait
  pacing, the channel handler instead of the callback, direct callbacks (on Zenoh's receiving thread),
  CPU affinity (alone and with the low-latency transport), a 0.1 ms GIL switch interval, the
  low-latency transport, nice −15, SCHED_FIFO (alone, with express, with the low-latency transport,
  with the channel), no CPU-latency request, and all of them. A period the emulator itself starts more
  than T_s/2 late (its physics or the OS) is an overrun, counted apart.
- **CPU-latency request**: both nodes hold a 0 µs PM QoS request by default (services.runtime.process.
  CpuLatencyRequest), so idle CPUs poll rather than halt; each run records whether each node held it,
  and the "no CPU-latency request" variants run without. The target in force before the runs is
  recorded too: another process holding a request of its own makes those variants poll all the same.
- **cost per period**: CPU time and context switches of each process (every thread) per period.
  Other jobs on the machine stretch the wall clock of a run far more than these, so they compare
  variants measured at different moments better than the rates do.

The controller is the shipped paper-a-empsc when the store holds it, else a short-horizon EMPSC
compiled into a scratch store (its look-up is cheaper, which flatters nothing but the runtime's share).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import random
import re
import statistics
import sys
import tempfile
import threading
import time

import zenoh

from services.bus import (
    LOOP_RX_THREADS,
    Channel,
    Command,
    Measurement,
    add_zenoh_arguments,
    config_from_args,
    declare_loop_publisher,
    decode,
    drive_key,
    encode,
    loop_callback,
    open_session,
)
from services.runtime.artefacts import ArtefactUnavailable, ControllerRef, load_from_store
from services.runtime.controller import build_controller
from services.runtime.process import (
    ENV_SWITCH_INTERVAL,
    Children,
    LatencyHistogram,
    add_process_arguments,
    cpu_latency_request,
    free_port,
    printer,
    process_usage,
    read_cpu_latency_target,
    stop_on_signals,
    tune_process,
)
from services.synthesis._settings import DEFAULT_STORE
from tests.integration.loop import compile_store

TARGET_LOCKSTEP_RATE = 5000.0
TARGET_MISS_FRACTION = 1e-3
TARGET_P99_S = 300e-6
LOCKSTEP_S = (5.0, 0.5)  # simulated seconds: full, quick
#: The drive's speed-loop period (services.plants), the 2 kHz of the targets.
T_S = 0.5e-3
REALTIME_S = (60.0, 2.0)  # wall-clock seconds per variant: full, quick
SHIPPED = "paper-a-empsc@latest"
DRIVE = "bench"
#: Bounds of the waits (s).
READY_TIMEOUT_S = 120.0
RUN_TIMEOUT_S = 900.0
#: The nodes' option that leaves idle CPUs free to halt (no PM QoS request).
NO_REQUEST = "--no-cpu-latency-request"
#: The nodes' option for Zenoh's low-latency transport (services.bus.session.low_latency).
LOW_LATENCY = "--zenoh-low-latency"
#: Both nodes' callbacks on Zenoh's receiving thread, not zenoh-python's callback thread.
DIRECT = ("--handler", "direct")
#: SCHED_FIFO priority of the variants that ask for one (both nodes).
RT_PRIORITY = "50"
#: The CPUs of the variants that pin the nodes, one for each: the first two this process may run on
#: (the machine of the README has two cores). With fewer, those variants cannot run and are left out.
_ALLOWED_CPUS = sorted(os.sched_getaffinity(0))
CAN_PIN = len(_ALLOWED_CPUS) >= 2
EMULATOR_CPU = ("--cpu", str(_ALLOWED_CPUS[0]))
RUNTIME_CPU = ("--cpu", str(_ALLOWED_CPUS[-1]))
#: name -> (emulator options, runtime options) of the lockstep runs.
LOCKSTEP_VARIANTS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "with truth": ((), ()),
    "without truth": (("--no-truth",), ()),
    "with truth, low-latency transport": ((LOW_LATENCY,), (LOW_LATENCY,)),
    "with truth, no CPU-latency request": ((NO_REQUEST,), (NO_REQUEST,)),
    "with truth, direct callbacks": (DIRECT, DIRECT),
    "with truth, SCHED_FIFO": (("--rt-priority", RT_PRIORITY), ("--rt-priority", RT_PRIORITY)),
    "with truth, SCHED_FIFO, low-latency": (
        ("--rt-priority", RT_PRIORITY, LOW_LATENCY),
        ("--rt-priority", RT_PRIORITY, LOW_LATENCY),
    ),
    "with truth, CPU affinity": (EMULATOR_CPU, RUNTIME_CPU),
    "with truth, low-latency, CPU affinity": ((LOW_LATENCY, *EMULATOR_CPU), (LOW_LATENCY, *RUNTIME_CPU)),
}
QUICK_LOCKSTEP = (
    "with truth",
    "with truth, no CPU-latency request",
    "with truth, direct callbacks",
    "with truth, low-latency, CPU affinity",
)
#: name -> (ping options, echo options) of the bus-alone ping-pong: the transports, and the options of
#: the fastest lockstep rows so far; the ping pinned as the emulator is, the echo as the runtime.
BUS_VARIANTS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "default transport": ((), ()),
    "low-latency transport": ((LOW_LATENCY,), (LOW_LATENCY,)),
    "direct callbacks": (DIRECT, DIRECT),
    "SCHED_FIFO, low-latency": (("--rt-priority", RT_PRIORITY, LOW_LATENCY),) * 2,
    "low-latency, CPU affinity": ((LOW_LATENCY, *EMULATOR_CPU), (LOW_LATENCY, *RUNTIME_CPU)),
}
#: Round trips of each ping-pong, full and quick: as many as the periods of a lockstep run.
BUS_ROUND_TRIPS = tuple(round(s / T_S) for s in LOCKSTEP_S)
#: The ping stops when a round trip takes longer than this (s): on loopback, one has been lost.
BUS_STALL_S = 5.0
#: How often the ping repeats its first measurement until the echo's subscription has reached it (s).
BUS_HELLO_S = 0.02
#: The synthetic measurements: a drive near 2000 rpm (rad/s), the spread of its speed and currents
#: (rad/s, A); their floats print at full length, as a drive's do.
BUS_OMEGA = 209.44
BUS_OMEGA_SPREAD = 0.5
BUS_CURRENT_SPREAD = 0.5
#: name -> (emulator options, runtime options, environment of both). Two cores here: the emulator on
#: CPU 0, the runtime on CPU 1. The last variant shortens Python's GIL switch interval from 5 ms to
#: 0.1 ms in both nodes.
VARIANTS: dict[str, tuple[tuple[str, ...], tuple[str, ...], dict[str, str]]] = {
    "baseline (callback, sleep pacing)": ((), (), {}),
    "baseline, no CPU-latency request": ((NO_REQUEST,), (NO_REQUEST,), {}),
    "express publishers": (("--express",), ("--express",), {}),
    "busy-wait pacing": (("--busy-wait",), (), {}),
    "channel handler (runtime)": ((), ("--handler", "channel"), {}),
    "channel handler (emulator, polled)": (("--handler", "channel"), (), {}),
    "direct callbacks": (DIRECT, DIRECT, {}),
    "cpu affinity": (EMULATOR_CPU, RUNTIME_CPU, {}),
    "cpu affinity + low-latency transport": ((*EMULATOR_CPU, LOW_LATENCY), (*RUNTIME_CPU, LOW_LATENCY), {}),
    "GIL switch interval 0.1 ms": ((), (), {ENV_SWITCH_INTERVAL: "0.0001"}),
    "low-latency transport": ((LOW_LATENCY,), (LOW_LATENCY,), {}),
    "nice -15": (("--nice", "-15"), ("--nice", "-15"), {}),
    "SCHED_FIFO": (("--rt-priority", RT_PRIORITY), ("--rt-priority", RT_PRIORITY), {}),
    "SCHED_FIFO + express": (
        ("--rt-priority", RT_PRIORITY, "--express"),
        ("--rt-priority", RT_PRIORITY, "--express"),
        {},
    ),
    "SCHED_FIFO + low-latency transport": (
        ("--rt-priority", RT_PRIORITY, LOW_LATENCY),
        ("--rt-priority", RT_PRIORITY, LOW_LATENCY),
        {},
    ),
    "SCHED_FIFO + channel (runtime)": (
        ("--rt-priority", RT_PRIORITY),
        ("--rt-priority", RT_PRIORITY, "--handler", "channel"),
        {},
    ),
    "all of them": (
        ("--express", "--busy-wait", *EMULATOR_CPU, "--rt-priority", RT_PRIORITY),
        ("--express", "--handler", "channel", *RUNTIME_CPU, "--rt-priority", RT_PRIORITY),
        {},
    ),
}
#: The quick run (a smoke test inside the test suite) tries only these, to stay short.
QUICK_VARIANTS = ("baseline (callback, sleep pacing)", "SCHED_FIFO")


def _pins(variant: tuple) -> bool:
    """Whether a variant (tuples of options, and maybe an environment) pins a node to a CPU."""
    return any("--cpu" in part for part in variant if isinstance(part, tuple))


def runnable(variants: dict[str, tuple]) -> dict[str, tuple]:
    """``variants`` without those that pin a node to a CPU when this machine offers fewer than two."""
    return variants if CAN_PIN else {name: v for name, v in variants.items() if not _pins(v)}


def _controller(scratch: pathlib.Path) -> tuple[pathlib.Path, str]:
    try:
        loaded = load_from_store(DEFAULT_STORE, ControllerRef.parse(SHIPPED))
        return DEFAULT_STORE, f"{loaded.manifest['name']}@{loaded.manifest['version']}"
    except ArtefactUnavailable:
        store = scratch / "store"
        return store, compile_store(store)[0]


def _summary(children: Children, name: str) -> dict:
    """The JSON of the child's last words, ``<name>: done {...}`` (the emulator, a ping-pong peer)."""
    prefix = f"{name}: done "
    for line in children.output(name).splitlines():
        if line.startswith(prefix):
            return json.loads(line.removeprefix(prefix))
    raise RuntimeError(f"{name} printed no summary:\n{children.output(name)[-2000:]}")


def _runtime_p99(children: Children, name: str) -> float | None:
    found = re.search(r"latency p99 (\d+) µs", children.output(name))
    return float(found.group(1)) * 1e-6 if found else None


def _runtime_counters(children: Children, name: str) -> dict:
    found = re.search(r"^runtime: stopped (\{.*\}) latency", children.output(name), re.MULTILINE)
    if found is None:
        raise RuntimeError(f"{name} printed no final counters:\n{children.output(name)[-2000:]}")
    return json.loads(found.group(1))


def _target_in_force() -> int | None:
    """The CPU-latency target (µs) before a run, None where it cannot be read."""
    try:
        return read_cpu_latency_target()
    except OSError:
        return None


def run_loop(
    folder: pathlib.Path,
    store: pathlib.Path,
    controller: str,
    emulator_args: tuple[str, ...],
    runtime_args: tuple[str, ...],
    wall_limit: float | None,
    env: dict[str, str] | None = None,
) -> dict:
    """One runtime and one emulator process; stops the emulator after ``wall_limit`` s if given."""
    children = Children(folder)
    target_before = _target_in_force()
    zenoh_args = ("--zenoh-port", str(free_port()))
    try:
        children.start(
            "runtime",
            "services.runtime",
            "serve",
            "runtime",
            "--drive",
            DRIVE,
            "--controller",
            controller,
            "--store",
            str(store),
            *runtime_args,
            *zenoh_args,
            env=env,
        )
        children.start(
            "emulator",
            "services.emulator",
            "serve",
            "emulator",
            "pmsm",
            "--drive",
            DRIVE,
            *emulator_args,
            *zenoh_args,
            env=env,
        )
        children.wait_for_line("runtime", "ready", READY_TIMEOUT_S)
        children.wait_for_line("emulator", "running", READY_TIMEOUT_S)
        emulator = children.children["emulator"]
        if wall_limit is not None:
            time.sleep(wall_limit)
            children.stop("emulator")
        emulator.wait(timeout=RUN_TIMEOUT_S)
        children.stop("runtime")
        summary = _summary(children, "emulator")
        summary["cpu_latency_target_before_us"] = target_before
        summary["runtime_compute_p99_s"] = _runtime_p99(children, "runtime")
        runtime = _runtime_counters(children, "runtime")
        summary["cpu_latency_held"] = {
            "emulator": bool(summary["cpu_latency_held"]),
            "runtime": bool(runtime["cpu_latency_held"]),
        }
        # what one period costs each process, whatever else the machine runs (see process_usage)
        periods = max(summary["period"], 1.0)
        summary["cpu_per_period_s"] = {
            "emulator": summary["cpu_s"] / periods,
            "runtime": runtime["cpu_s"] / periods,
        }
        summary["switches_per_period"] = {
            "emulator": summary["context_switches"] / periods,
            "runtime": runtime["context_switches"] / periods,
        }
        return summary
    finally:
        children.stop_all()


def _lockstep(
    folder: pathlib.Path, store: pathlib.Path, controller: str, seconds: float, variant: tuple
) -> dict:
    emulator_args, runtime_args = variant
    args = ("--mode", "lockstep", "--duration", str(seconds), *emulator_args)
    s = run_loop(folder, store, controller, args, runtime_args, None)
    return {
        "periods": s["period"],
        "wall_s": s["wall_s"],
        "periods_per_s": s["period"] / s["wall_s"],
        "physics_share": s["physics_s"] / s["wall_s"],
        "periods_per_s_without_physics": s["period"] / s["wait_s"] if s["wait_s"] else None,
        "round_trip_p50_s": s["latency_p50"],
        "round_trip_p99_s": s["latency_p99"],
        "runtime_compute_p99_s": s["runtime_compute_p99_s"],
        "cpu_latency_held": s["cpu_latency_held"],
        "cpu_latency_target_before_us": s["cpu_latency_target_before_us"],
        "cpu_per_period_s": s["cpu_per_period_s"],
        "switches_per_period": s["switches_per_period"],
    }


def _realtime(
    folder: pathlib.Path,
    store: pathlib.Path,
    controller: str,
    seconds: float,
    emulator_args: tuple[str, ...],
    runtime_args: tuple[str, ...],
    env: dict[str, str],
) -> dict:
    s = run_loop(
        folder, store, controller, ("--mode", "realtime", *emulator_args), runtime_args, seconds, env
    )
    periods = max(s["period"], 1.0)
    return {
        "periods": s["period"],
        "wall_s": s["wall_s"],
        "periods_per_s": s["period"] / s["wall_s"],
        "missed_fraction": s["misses"] / periods,
        "late_commands": s["late"],
        "overrun_fraction": s["overruns"] / periods,
        "physics_share": s["physics_s"] / s["wall_s"],
        "latency_p50_s": s["latency_p50"],
        "latency_p99_s": s["latency_p99"],
        "runtime_compute_p99_s": s["runtime_compute_p99_s"],
        "safe_entries": s["safe_entries"],
        "cpu_latency_held": s["cpu_latency_held"],
        "cpu_latency_target_before_us": s["cpu_latency_target_before_us"],
        "cpu_per_period_s": s["cpu_per_period_s"],
        "switches_per_period": s["switches_per_period"],
    }


def _measurement(k: int, rng: random.Random) -> Measurement:
    return Measurement(
        seq=k,
        t=k * T_S,
        theta_e=rng.uniform(0.0, 2 * math.pi),
        omega_m=rng.gauss(BUS_OMEGA, BUS_OMEGA_SPREAD),
        i_dq=(rng.gauss(0.0, BUS_CURRENT_SPREAD), rng.gauss(0.0, BUS_CURRENT_SPREAD)),
    )


def _controller_answer_s(store: pathlib.Path, controller: str, count: int) -> float:
    """Median time (s) of the runtime's controller answering a measurement, in this process: the part
    of a lockstep period that the bus-alone echo leaves out."""
    answer = build_controller(load_from_store(store, ControllerRef.parse(controller))).answer
    rng = random.Random(0)
    times = []
    for k in range(count):
        m = _measurement(k, rng)
        started = time.perf_counter_ns()
        answer(m, BUS_OMEGA)
        times.append(time.perf_counter_ns() - started)
    return statistics.median(times) * 1e-9


def _loop_publisher(session: zenoh.Session, channel: Channel) -> zenoh.Publisher:
    """A publisher declared as the nodes declare their measurement and command publishers."""
    return declare_loop_publisher(session, drive_key(DRIVE, channel))


def _loop_subscriber(session: zenoh.Session, channel: Channel, callback, handler: str) -> zenoh.Subscriber:
    """A subscriber with the nodes' callback handlers ("direct": on Zenoh's receiving thread)."""
    return session.declare_subscriber(drive_key(DRIVE, channel), loop_callback(callback, handler))


class _Ping:
    """The emulator's share of a lockstep period without the physics: measurement k+1 goes out from the
    callback of the command answering k, as in services.emulator.node's lockstep."""

    def __init__(self, session: zenoh.Session, round_trips: int, handler: str) -> None:
        self.round_trips = round_trips
        self.k = 0  # the measurement awaiting its command; 0 is the hello, not timed
        self.latencies = LatencyHistogram()
        self.measurement_bytes = self.command_bytes = 0
        self.hello = threading.Event()
        self.done = threading.Event()
        self._rng = random.Random(0)
        self._published_at = 0
        self._publisher = _loop_publisher(session, Channel.MEASUREMENT)
        self._subscriber = _loop_subscriber(session, Channel.COMMAND, self._on_command, handler)

    def publish(self, k: int) -> None:
        data = encode(_measurement(k, self._rng))
        self.measurement_bytes += len(data)
        self._published_at = time.perf_counter_ns()
        self._publisher.put(data)

    def _on_command(self, sample: zenoh.Sample) -> None:
        received = time.perf_counter_ns()
        data = sample.payload.to_bytes()
        command = decode(data, Command)
        if command.measurement_seq != self.k:
            return  # a late answer to a repeated hello
        if self.k == 0:
            self.hello.set()
            return
        self.latencies.add(received - self._published_at)
        self.command_bytes += len(data)
        if self.k == self.round_trips:
            self.done.set()
            return
        self.k += 1
        self.publish(self.k)

    def run(self, stop: threading.Event) -> dict:
        """Say hello until the echo answers, then the round trips; stops at a stall or a signal."""
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not self.hello.is_set():
            if stop.is_set() or time.monotonic() > deadline:
                return {"round_trips": 0, "completed": False, "why": "no answer to the hello"}
            self.publish(0)
            self.hello.wait(BUS_HELLO_S)
        self.measurement_bytes = 0
        usage = process_usage()
        started = time.perf_counter()
        self.k = 1
        self.publish(1)
        seen, why = 0, ""
        while not self.done.wait(BUS_STALL_S):
            if stop.is_set() or self.k == seen:
                why = "stopped by signal" if stop.is_set() else f"no answer to measurement {self.k}"
                break
            seen = self.k
        wall_s = time.perf_counter() - started
        cpu_s, switches = process_usage()
        self._subscriber.undeclare()
        timed = self.latencies.count
        p50, p99 = self.latencies.percentiles()
        return {
            "round_trips": timed,
            "completed": not why,
            "why": why,
            "wall_s": wall_s,
            "p50_s": p50,
            "p99_s": p99,
            "measurement_bytes": self.measurement_bytes / max(self.k, 1),
            "command_bytes": self.command_bytes / max(timed, 1),
            "cpu_s": cpu_s - usage[0],
            "context_switches": switches - usage[1],
        }


def _echo(session: zenoh.Session, controller: str, handler: str, stop: threading.Event, report) -> dict:
    """The runtime's share of a period without the controller: decode the measurement, answer it."""
    publisher = _loop_publisher(session, Channel.COMMAND)
    answered = 0

    def on_measurement(sample: zenoh.Sample) -> None:
        nonlocal answered
        m = decode(sample.payload.to_bytes(), Measurement)
        command = Command(
            seq=answered,
            t=m.t,
            measurement_seq=m.seq,
            i_q_ref=m.i_dq[1],
            omega_ref=m.omega_m,
            controller=controller,
        )
        publisher.put(encode(command))
        answered += 1

    subscriber = _loop_subscriber(session, Channel.MEASUREMENT, on_measurement, handler)
    usage = process_usage()
    report("echo: ready")
    # the orchestrator stops it; the bound keeps an orphan from running on
    stop.wait(RUN_TIMEOUT_S)
    cpu_s, switches = process_usage()
    subscriber.undeclare()
    return {"answered": answered, "cpu_s": cpu_s - usage[0], "context_switches": switches - usage[1]}


def _bus_peer(args: argparse.Namespace) -> int:
    """One peer of the ping-pong, in a process set up as the nodes set theirs up
    (services/emulator/commands.py, services/runtime/commands.py)."""
    report = printer()
    tune_process(args, report)
    stop = stop_on_signals()
    with cpu_latency_request(args, report) as request, open_session(config_from_args(args)) as session:
        if args.role == "ping":
            summary = _Ping(session, args.round_trips, args.handler).run(stop)
        else:
            summary = _echo(session, args.controller, args.handler, stop, report)
        summary["cpu_latency_held"] = request.held
    report(f"{args.role}: done {json.dumps(summary)}")
    return 0 if summary.get("completed", True) else 1


def _bus_alone(
    folder: pathlib.Path, controller: str, round_trips: int, variant: tuple[tuple[str, ...], tuple[str, ...]]
) -> dict:
    """The ping-pong between two processes; both are stopped whatever happens."""
    children = Children(folder)
    target_before = _target_in_force()
    ping_options, echo_options = variant
    port = ("--zenoh-port", str(free_port()))
    peer = ("tests.benchmarks.bench_loop", "bus-peer")
    try:
        children.start("echo", *peer, "echo", "--controller", controller, *port, *echo_options)
        children.wait_for_line("echo", "ready", READY_TIMEOUT_S)
        children.start("ping", *peer, "ping", "--round-trips", str(round_trips), *port, *ping_options)
        children.children["ping"].wait(timeout=RUN_TIMEOUT_S)
        children.stop("echo")
        ping, echo = _summary(children, "ping"), _summary(children, "echo")
    finally:
        children.stop_all()
    if not ping["completed"]:
        raise RuntimeError(f"bus alone {variant}: {ping['why']} after {ping['round_trips']} round trips")
    n = ping["round_trips"]
    return {
        "round_trips": n,
        "wall_s": ping["wall_s"],
        "round_trips_per_s": n / ping["wall_s"],
        "round_trip_p50_s": ping["p50_s"],
        "round_trip_p99_s": ping["p99_s"],
        "measurement_bytes": ping["measurement_bytes"],
        "command_bytes": ping["command_bytes"],
        "cpu_latency_held": {"ping": ping["cpu_latency_held"], "echo": echo["cpu_latency_held"]},
        "cpu_latency_target_before_us": target_before,
        "cpu_per_period_s": {"ping": ping["cpu_s"] / n, "echo": echo["cpu_s"] / n},
        "switches_per_period": {"ping": ping["context_switches"] / n, "echo": echo["context_switches"] / n},
    }


def main(quick: bool = False, lockstep_only: bool = False) -> dict:
    """Run every measurement (lockstep alone with ``lockstep_only``), print a table, return the numbers."""
    lockstep_s, realtime_s = LOCKSTEP_S[quick], REALTIME_S[quick]
    if not CAN_PIN:
        print(f"bench_loop: this process may run on CPU {_ALLOWED_CPUS} only: the variants that pin each "
              "node to a CPU of its own are left out", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        scratch = pathlib.Path(tmp)
        store, controller = _controller(scratch)
        # The numbers depend on what else the two cores run: the load average goes with them.
        results: dict = {
            "controller": controller,
            "load_average_before": os.getloadavg(),
            "lockstep": {},
            "bus_alone": {},
            "realtime": {},
        }
        lockstep = {k: v for k, v in runnable(LOCKSTEP_VARIANTS).items() if not quick or k in QUICK_LOCKSTEP}
        for index, (name, variant) in enumerate(lockstep.items()):
            folder = scratch / f"lockstep-{index}"
            results["lockstep"][name] = _lockstep(folder, store, controller, lockstep_s, variant)
            print(f"lockstep {name}: {json.dumps(results['lockstep'][name])}", flush=True)
        for index, (name, variant) in enumerate(runnable(BUS_VARIANTS).items()):
            folder = scratch / f"bus-{index}"
            results["bus_alone"][name] = _bus_alone(folder, controller, BUS_ROUND_TRIPS[quick], variant)
            print(f"bus alone {name}: {json.dumps(results['bus_alone'][name])}", flush=True)
        results["controller_answer_s"] = _controller_answer_s(store, controller, BUS_ROUND_TRIPS[quick])
        variants = {
            k: v
            for k, v in runnable(VARIANTS).items()
            if not lockstep_only and (not quick or k in QUICK_VARIANTS)
        }
        for index, (name, (emulator_args, runtime_args, env)) in enumerate(variants.items()):
            results["realtime"][name] = _realtime(
                scratch / f"realtime-{index}", store, controller, realtime_s, emulator_args, runtime_args, env
            )
            print(f"realtime {name}: {json.dumps(results['realtime'][name])}", flush=True)
    results["load_average_after"] = os.getloadavg()
    best = max(r["periods_per_s"] for r in results["lockstep"].values())
    rt = results["realtime"]
    bus_best = max(r["round_trips_per_s"] for r in results["bus_alone"].values())
    # a lockstep period holds a round trip, a drive step and the controller's answer one after another
    step_s = min(r["physics_share"] / r["periods_per_s"] for r in results["lockstep"].values())
    answer_s = results["controller_answer_s"]
    results["targets"] = {
        "lockstep_rate": {
            "target": TARGET_LOCKSTEP_RATE,
            "best": best,
            "met": best >= TARGET_LOCKSTEP_RATE,
            "bus_alone_best": bus_best,
            "drive_step_s": step_s,
            "controller_answer_s": answer_s,
            "ceiling": 1.0 / (1.0 / bus_best + step_s + answer_s),
        },
    }
    if rt:
        results["targets"]["realtime_missed_fraction"] = {
            "target": TARGET_MISS_FRACTION,
            "best": min(v["missed_fraction"] for v in rt.values()),
        }
        results["targets"]["realtime_p99_s"] = {
            "target": TARGET_P99_S,
            "best": min(v["latency_p99_s"] or float("inf") for v in rt.values()),
        }
        for key in ("realtime_missed_fraction", "realtime_p99_s"):
            target = results["targets"][key]
            target["met"] = target["best"] <= target["target"]
    _print_table(results)
    return results


def _us(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e6:.0f}"


def _cost(r: dict) -> str:
    """CPU µs and context switches per period of each process (emulator / runtime, or ping / echo)."""
    cpu = "/".join(f"{v * 1e6:.0f}" for v in r["cpu_per_period_s"].values())
    switches = "/".join(f"{v:.1f}" for v in r["switches_per_period"].values())
    return f"{cpu} {switches}"


def _request(r: dict) -> str:
    """Which nodes held the CPU-latency request, and the target in force before the run (µs)."""
    held = "+".join(node[0] for node, yes in r["cpu_latency_held"].items() if yes) or "none"
    before = r["cpu_latency_target_before_us"]
    return f"{held}/{'?' if before is None else before}"


#: Width of the first column of the printed tables: the longest row name.
NAME_WIDTH = max(len(name) for name in (*LOCKSTEP_VARIANTS, *BUS_VARIANTS, *VARIANTS))


def _print_table(results: dict) -> None:
    print(
        f"\ncontroller {results['controller']}, load average before/after "
        f"{results['load_average_before'][0]:.1f}/{results['load_average_after'][0]:.1f} "
        f"on {os.cpu_count()} CPUs"
    )
    print(
        f"{'lockstep':<{NAME_WIDTH}} {'periods/s':>10} {'w/o physics':>12} {'physics':>8} "
        f"{'rt p50 µs':>10} {'rt p99 µs':>10} {'cpu µs, switches':>17} {'request':>14}"
    )
    for name, r in results["lockstep"].items():
        print(
            f"{name:<{NAME_WIDTH}} {r['periods_per_s']:>10.0f} "
            f"{r['periods_per_s_without_physics'] or 0:>12.0f} "
            f"{r['physics_share']:>8.0%} {_us(r['round_trip_p50_s']):>10} {_us(r['round_trip_p99_s']):>10} "
            f"{_cost(r):>17} {_request(r):>14}"
        )
    print(
        f"\n{'bus alone: ping-pong, no physics':<{NAME_WIDTH}} {'trips/s':>10} {'bytes m/c':>12} {'':>8} "
        f"{'rt p50 µs':>10} {'rt p99 µs':>10} {'cpu µs, switches':>17} {'request':>14}"
    )
    for name, r in results["bus_alone"].items():
        print(
            f"{name:<{NAME_WIDTH}} {r['round_trips_per_s']:>10.0f} "
            f"{r['measurement_bytes']:>6.0f}/{r['command_bytes']:<5.0f} {'':>8} "
            f"{_us(r['round_trip_p50_s']):>10} {_us(r['round_trip_p99_s']):>10} "
            f"{_cost(r):>17} {_request(r):>14}"
        )
    print(
        f"\n{'realtime, T_s = 0.5 ms':<{NAME_WIDTH}} {'periods/s':>10} {'missed':>8} {'overrun':>8} "
        f"{'p50 µs':>8} {'p99 µs':>8} {'rt p99 µs':>10} {'cpu µs, switches':>17} {'request':>14}"
    )
    for name, r in results["realtime"].items():
        print(
            f"{name:<{NAME_WIDTH}} {r['periods_per_s']:>10.0f} {r['missed_fraction']:>8.2%} "
            f"{r['overrun_fraction']:>8.1%} "
            f"{_us(r['latency_p50_s']):>8} {_us(r['latency_p99_s']):>8} "
            f"{_us(r['runtime_compute_p99_s']):>10} {_cost(r):>17} {_request(r):>14}"
        )
    print(
        "cpu µs, switches: CPU time and context switches per period (round trip), emulator/runtime "
        "(ping/echo), every thread"
    )
    print("request: which processes held the CPU-latency request / the target in force before, µs\n")
    for key, t in results["targets"].items():
        verdict = "met" if t["met"] else "MISSED"
        ceiling = (
            f" (bus alone {t['bus_alone_best']:.0f} round trips/s; with the {_us(t['drive_step_s'])} µs "
            f"drive step and the {_us(t['controller_answer_s'])} µs controller, "
            f"at most {t['ceiling']:.0f} periods/s)"
            if "ceiling" in t
            else ""
        )
        print(f"{key}: best {t['best']:.4g} against {t['target']:.4g}: {verdict}{ceiling}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs: a smoke test")
    parser.add_argument("--lockstep-only", action="store_true", help="skip the realtime runs")
    # the benchmark starts its ping-pong peers as `bus-peer ping|echo`
    peers = parser.add_subparsers(dest="command")
    peer = peers.add_parser("bus-peer", help="one peer of the bus-alone ping-pong")
    peer.add_argument("role", choices=("ping", "echo"))
    peer.add_argument("--round-trips", type=int, default=BUS_ROUND_TRIPS[0], help="ping: how many")
    peer.add_argument("--controller", default=SHIPPED, help="echo: the label its commands carry")
    peer.add_argument("--handler", choices=("callback", "direct"), default="callback", help="as the nodes'")
    add_process_arguments(peer.add_argument_group("process, as the nodes'"))
    add_zenoh_arguments(peer, rx_threads=LOOP_RX_THREADS)
    args = parser.parse_args()
    if args.command == "bus-peer":
        sys.exit(_bus_peer(args))
    main(quick=args.quick, lockstep_only=args.lockstep_only)
