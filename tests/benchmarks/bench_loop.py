"""The closed loop over Zenoh between separate processes (issue 5, "Targets").

    .venv/bin/python -m tests.benchmarks.bench_loop            # lockstep 5 s, realtime 60 s per variant
    .venv/bin/python -m tests.benchmarks.bench_loop --quick    # lockstep 0.5 s, realtime 2 s per variant
    .venv/bin/python -m tests.benchmarks.bench_loop --quick --lockstep-only   # no realtime runs

- **lockstep**: closed-loop periods per second of wall clock, emulator and runtime in two processes
  (target ≥ 5000/s), with and without the truth channel, over Zenoh's low-latency transport, without
  the CPU-latency request, with both nodes' callbacks on Zenoh's receiving thread (direct), and under
  SCHED_FIFO (alone and with the low-latency transport).
  The emulator reports where its wall clock went: waiting for the command (bus + runtime) or
  simulating the drive (services.plants.PMSMDrive.step), so the rate the bus and runtime alone would
  allow (periods / wait time) is reported beside the real one.
- **realtime** at T_s = 0.5 ms (2 kHz): the fraction of periods whose command missed its deadline
  (one period after the measurement; target ≤ 0.1 %) and the p99 measurement-to-command latency seen
  by the emulator (target < 300 µs), for each variant of VARIANTS: express publishers, busy-wait
  pacing, the channel handler instead of the callback, direct callbacks (on Zenoh's receiving thread),
  CPU affinity, a 0.1 ms GIL switch interval, the low-latency transport, nice −15, SCHED_FIFO (alone,
  with express, with the low-latency transport, with the channel), no CPU-latency request, and all
  of them. A period the emulator
  itself starts more than T_s/2 late (its physics or the OS) is an overrun, counted apart.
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
import os
import pathlib
import re
import tempfile
import time

from services.runtime.artefacts import ArtefactUnavailable, ControllerRef, load_from_store
from services.runtime.process import ENV_SWITCH_INTERVAL, Children, free_port, read_cpu_latency_target
from services.synthesis._settings import DEFAULT_STORE
from tests.integration.loop import compile_store

TARGET_LOCKSTEP_RATE = 5000.0
TARGET_MISS_FRACTION = 1e-3
TARGET_P99_S = 300e-6
LOCKSTEP_S = (5.0, 0.5)  # simulated seconds: full, quick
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
}
QUICK_LOCKSTEP = ("with truth", "with truth, no CPU-latency request", "with truth, direct callbacks")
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
    "cpu affinity": (("--cpu", "0"), ("--cpu", "1"), {}),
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
        ("--express", "--busy-wait", "--cpu", "0", "--rt-priority", RT_PRIORITY),
        ("--express", "--handler", "channel", "--cpu", "1", "--rt-priority", RT_PRIORITY),
        {},
    ),
}
#: The quick run (a smoke test inside the test suite) tries only these, to stay short.
QUICK_VARIANTS = ("baseline (callback, sleep pacing)", "SCHED_FIFO")


def _controller(scratch: pathlib.Path) -> tuple[pathlib.Path, str]:
    try:
        loaded = load_from_store(DEFAULT_STORE, ControllerRef.parse(SHIPPED))
        return DEFAULT_STORE, f"{loaded.manifest['name']}@{loaded.manifest['version']}"
    except ArtefactUnavailable:
        store = scratch / "store"
        return store, compile_store(store)[0]


def _summary(children: Children, name: str) -> dict:
    for line in children.output(name).splitlines():
        if line.startswith("emulator: done "):
            return json.loads(line.removeprefix("emulator: done "))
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


def main(quick: bool = False, lockstep_only: bool = False) -> dict:
    """Run every measurement (lockstep alone with ``lockstep_only``), print a table, return the numbers."""
    lockstep_s, realtime_s = LOCKSTEP_S[quick], REALTIME_S[quick]
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        scratch = pathlib.Path(tmp)
        store, controller = _controller(scratch)
        # The numbers depend on what else the two cores run: the load average goes with them.
        results: dict = {
            "controller": controller,
            "load_average_before": os.getloadavg(),
            "lockstep": {},
            "realtime": {},
        }
        lockstep = {k: v for k, v in LOCKSTEP_VARIANTS.items() if not quick or k in QUICK_LOCKSTEP}
        for index, (name, variant) in enumerate(lockstep.items()):
            folder = scratch / f"lockstep-{index}"
            results["lockstep"][name] = _lockstep(folder, store, controller, lockstep_s, variant)
            print(f"lockstep {name}: {json.dumps(results['lockstep'][name])}", flush=True)
        variants = {
            k: v for k, v in VARIANTS.items() if not lockstep_only and (not quick or k in QUICK_VARIANTS)
        }
        for index, (name, (emulator_args, runtime_args, env)) in enumerate(variants.items()):
            results["realtime"][name] = _realtime(
                scratch / f"realtime-{index}", store, controller, realtime_s, emulator_args, runtime_args, env
            )
            print(f"realtime {name}: {json.dumps(results['realtime'][name])}", flush=True)
    results["load_average_after"] = os.getloadavg()
    best = max(r["periods_per_s"] for r in results["lockstep"].values())
    rt = results["realtime"]
    results["targets"] = {
        "lockstep_rate": {"target": TARGET_LOCKSTEP_RATE, "best": best, "met": best >= TARGET_LOCKSTEP_RATE},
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
    """CPU µs and context switches per period, emulator / runtime."""
    cpu, switches = r["cpu_per_period_s"], r["switches_per_period"]
    return (
        f"{cpu['emulator'] * 1e6:.0f}/{cpu['runtime'] * 1e6:.0f} "
        f"{switches['emulator']:.1f}/{switches['runtime']:.1f}"
    )


def _request(r: dict) -> str:
    """Which nodes held the CPU-latency request, and the target in force before the run (µs)."""
    held = "+".join(node[0] for node, yes in r["cpu_latency_held"].items() if yes) or "none"
    before = r["cpu_latency_target_before_us"]
    return f"{held}/{'?' if before is None else before}"


def _print_table(results: dict) -> None:
    print(
        f"\ncontroller {results['controller']}, load average before/after "
        f"{results['load_average_before'][0]:.1f}/{results['load_average_after'][0]:.1f} "
        f"on {os.cpu_count()} CPUs"
    )
    print(
        f"{'lockstep':<34} {'periods/s':>10} {'w/o physics':>12} {'physics':>8} "
        f"{'rt p50 µs':>10} {'rt p99 µs':>10} {'cpu µs, switches':>17} {'request':>14}"
    )
    for name, r in results["lockstep"].items():
        print(
            f"{name:<34} {r['periods_per_s']:>10.0f} {r['periods_per_s_without_physics'] or 0:>12.0f} "
            f"{r['physics_share']:>8.0%} {_us(r['round_trip_p50_s']):>10} {_us(r['round_trip_p99_s']):>10} "
            f"{_cost(r):>17} {_request(r):>14}"
        )
    print(
        f"\n{'realtime, T_s = 0.5 ms':<34} {'periods/s':>10} {'missed':>8} {'overrun':>8} {'p50 µs':>8} "
        f"{'p99 µs':>8} {'rt p99 µs':>10} {'cpu µs, switches':>17} {'request':>14}"
    )
    for name, r in results["realtime"].items():
        print(
            f"{name:<34} {r['periods_per_s']:>10.0f} {r['missed_fraction']:>8.2%} "
            f"{r['overrun_fraction']:>8.1%} "
            f"{_us(r['latency_p50_s']):>8} {_us(r['latency_p99_s']):>8} "
            f"{_us(r['runtime_compute_p99_s']):>10} {_cost(r):>17} {_request(r):>14}"
        )
    print("cpu µs, switches: CPU time and context switches per period, emulator/runtime (every thread)")
    print("request: which nodes held the CPU-latency request (e, r) / the target in force before, µs\n")
    for key, t in results["targets"].items():
        print(f"{key}: best {t['best']:.4g} against {t['target']:.4g}: {'met' if t['met'] else 'MISSED'}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs: a smoke test")
    parser.add_argument("--lockstep-only", action="store_true", help="skip the realtime runs")
    args = parser.parse_args()
    main(quick=args.quick, lockstep_only=args.lockstep_only)
