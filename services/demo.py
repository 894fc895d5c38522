"""``empc demo --out DIR``: paper A's 10 s scenario closed over Zenoh, recorded and reported.

The steps, in order:

1. the artefact: the shipped one from the store (compiled into it first if it is missing);
2. the PI baseline, offline (services.control.simulation.run_scenario), in a worker process while
   the live loop runs;
3. the logger, the runtime and the emulator as separate processes, peers on loopback Zenoh;
4. the scenario in lockstep: a step to 2000 rpm at t = 0, 0.1 Nm of load over [7 s, 9 s);
5. session.mcap, then report.md, metrics.json and PNG plots in DIR: the session read back as a run
   (services.reports.runlog.read_run), its figures of merit those of every report
   (services.reports.summary.run_metrics) over the demo's steady window.

Every child process is stopped on the way out, whatever happens (finally, SIGTERM/SIGINT, atexit).
"""

from __future__ import annotations

import argparse
import atexit
import json
import math
import pathlib
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

from services.bus import Channel, Status, decode, drive_key, peer_config
from services.control.params import PAPER_A, RPM_PER_RAD_S
from services.control.pi import PISpeedController
from services.control.simulation import SimulationResult, run_scenario
from services.progress import ProgressBar
from services.reports.runlog import LoggedRun, read_run
from services.reports.summary import run_metrics
from services.runtime.artefacts import ArtefactUnavailable, ControllerRef, load_from_store
from services.runtime.process import Children, free_port
from services.synthesis._settings import DEFAULT_STORE

#: Paper A's scenario (Section V): speed step at t = 0, load step on over [LOAD_FROM, LOAD_TO).
SPEED_RPM = 2000.0
DURATION_S = 10.0
LOAD_NM = 0.1
LOAD_FROM_S = 7.0
LOAD_TO_S = 9.0
#: The controller run by default: our tuned EMPSC, a shipped seed (services/synthesis/seeds.py).
DEFAULT_CONTROLLER = "paper-a-empsc-tuned@latest"
DRIVE_ID = "demo"
SEED = 0
#: Steady-state window of SR, TRF and THD (s): settled after the step, before the load.
STEADY_FROM_S = 5.0
STEADY_TO_S = LOAD_FROM_S
#: Bounds of the waits (s): children to come up, the whole live run, the baseline afterwards.
READY_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 600.0
#: Status polls for the progress bar (s).
PROGRESS_POLL_S = 0.2
#: Length of the torque plot's window (s): a few electrical periods in steady state.
TORQUE_PLOT_SPAN_S = 0.03
#: The figures the demo reports: its name for each (rpm, %, s), and the RunMetrics field it is.
REPORTED_METRICS = (
    ("SR_rpm", "SR"),
    ("SR_true_rpm", "SR_true"),
    ("TRF_percent", "TRF"),
    ("THD_percent", "THD"),
    ("overshoot_rpm", "overshoot"),
    ("settling_time_s", "settling"),
    ("load_dip_rpm", "load_dip"),
    ("load_recovery_s", "load_recovery"),
)


@dataclass(frozen=True)
class Scenario:
    """Paper A's scenario; a shorter run (``--duration``) scales every instant with its length."""

    duration: float = DURATION_S

    def _at(self, t: float) -> float:
        return t * self.duration / DURATION_S

    @property
    def load_from(self) -> float:
        return self._at(LOAD_FROM_S)

    @property
    def load_to(self) -> float:
        return self._at(LOAD_TO_S)

    @property
    def steady(self) -> tuple[float, float]:
        return self._at(STEADY_FROM_S), self._at(STEADY_TO_S)


def _baseline(sc: Scenario, seed: int) -> SimulationResult:
    """The PI baseline, offline (run in a worker process)."""
    from services.plants import PMSMDrive

    return run_scenario(
        PISpeedController(), PMSMDrive(seed=seed), SPEED_RPM, sc.duration, LOAD_NM, sc.load_from, sc.load_to
    )


def ensure_artefact(store: pathlib.Path, controller: str) -> str:
    """NAME@VERSION of the artefact to run, compiling the shipped seed into the store if it is missing."""
    ref = ControllerRef.parse(controller)
    try:
        loaded = load_from_store(store, ref)
    except ArtefactUnavailable:
        from services.synthesis.rebuild import rebuild_seeds
        from services.synthesis.seeds import SEEDS
        from services.synthesis.store import ArtefactStore

        if ref.name not in SEEDS or ref.version != "latest":
            raise
        print(f"demo: {ref} is not in {store}; compiling the shipped seed (this takes a while)", flush=True)
        rebuild_seeds(ArtefactStore(store))
        loaded = load_from_store(store, ref)
    return f"{loaded.manifest['name']}@{loaded.manifest['version']}"


def scenario_config(sc: Scenario) -> dict[str, Any]:
    """The scenario as services.control.simulation.run_scenario records it in a run's config."""
    return {"speed_rpm": SPEED_RPM, "duration": sc.duration, "load_nm": LOAD_NM,
            "load_from": sc.load_from, "load_to": sc.load_to}


def scenario_metrics(result: SimulationResult, sc: Scenario) -> dict[str, float]:
    """Paper A's figures of merit of one run (rpm, %, s): services.reports.summary.run_metrics over the
    demo's steady window, under the demo's names (REPORTED_METRICS)."""
    m = run_metrics(result, steady=sc.steady)
    return {name: getattr(m, attribute) for name, attribute in REPORTED_METRICS}


def write_plots(
    out: pathlib.Path, live: SimulationResult, pi: SimulationResult, label: str, sc: Scenario
) -> list[pathlib.Path]:
    """speed.png, load_step.png, torque.png; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    rpm = RPM_PER_RAD_S

    def save(fig: Any, name: str) -> None:
        path = out / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    fig, (ax, ax_i) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    # the live run first, so the PI drawn over it stays visible where the live one chatters
    ax.plot(live.t, live.omega_m * rpm, lw=0.7, color="C1", label=f"{label} (live, Zenoh lockstep)")
    ax.plot(pi.t, pi.omega_m * rpm, lw=0.7, color="C0", label="PI (offline)")
    ax.axhline(SPEED_RPM, color="k", lw=0.5, ls="--")
    ax.axvspan(sc.load_from, sc.load_to, color="0.9", label=f"{LOAD_NM} Nm load")
    ax.set_ylabel("measured speed (rpm)")
    ax.legend(loc="lower right")
    ax_i.plot(live.t, live.i_q_ref, lw=0.5, color="C1", label=label)
    ax_i.plot(pi.t, pi.i_q_ref, lw=0.5, color="C0", label="PI")
    ax_i.set_ylabel("i_q_ref (A)")
    ax_i.set_xlabel("t (s)")
    ax_i.legend(loc="upper right")
    save(fig, "speed.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    for trace, name in ((pi, "PI"), (live, label)):
        window = (trace.t >= sc.load_from - 0.2) & (trace.t < sc.load_to + 0.5)
        ax.plot(trace.t[window], trace.omega_m[window] * rpm, lw=0.7, label=name)
    ax.axvspan(sc.load_from, sc.load_to, color="0.9")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("measured speed (rpm)")
    ax.set_title("load step response")
    ax.legend()
    save(fig, "load_step.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    for trace, name in ((pi, "PI"), (live, label)):
        start = sc.steady[1] - TORQUE_PLOT_SPAN_S
        window = (trace.truth_t >= start) & (trace.truth_t < sc.steady[1])
        ax.plot(trace.truth_t[window], trace.truth_tau_m[window], lw=0.8, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("generated torque τ_m (Nm)")
    ax.set_title("torque ripple in steady state (truth channel)")
    ax.legend()
    save(fig, "torque.png")
    return paths


def _wait_for_emulator(children: Children, port: int, total_periods: int) -> None:
    """Until the emulator exits, with a progress bar fed by its status messages."""
    import zenoh

    bar = ProgressBar("demo: lockstep loop", total=total_periods)
    latest = {"period": 0.0}

    def on_status(sample: zenoh.Sample) -> None:
        status = decode(sample.payload.to_bytes(), Status)
        if status.node == "emulator":
            latest["period"] = status.counters.get("period", latest["period"])

    emulator = children.children["emulator"]
    deadline = time.monotonic() + RUN_TIMEOUT_S
    with zenoh.open(peer_config(port)) as session:
        subscriber = session.declare_subscriber(drive_key(DRIVE_ID, "status"), on_status)
        while emulator.poll() is None:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the emulator did not finish within {RUN_TIMEOUT_S:g} s")
            bar.update(latest["period"], note="periods")
            time.sleep(PROGRESS_POLL_S)
        subscriber.undeclare()
    bar.close(total_periods, note="periods")
    if emulator.returncode != 0:
        raise RuntimeError(
            f"the emulator failed ({emulator.returncode}):\n{children.output('emulator')[-2000:]}"
        )


def run_demo(
    out: pathlib.Path,
    controller: str = DEFAULT_CONTROLLER,
    store: pathlib.Path = DEFAULT_STORE,
    duration: float = DURATION_S,
) -> dict[str, Any]:
    """Everything of the module docstring; returns the report's content."""
    started = time.perf_counter()
    sc = Scenario(duration)
    out.mkdir(parents=True, exist_ok=True)
    session_path = out / "session.mcap"
    session_path.unlink(missing_ok=True)
    label = ensure_artefact(store, controller)
    print(f"demo: controller {label} from {store}", flush=True)
    children = Children(out / "logs")
    # Stop the children on every way out: return, exception, SIGTERM/SIGINT, interpreter exit.
    atexit.register(children.stop_all)
    previous_handlers = {}
    if threading.current_thread() is threading.main_thread():
        for number in (signal.SIGTERM, signal.SIGINT):
            previous_handlers[number] = signal.signal(number, _raise_interrupt)
    pool = ProcessPoolExecutor(max_workers=1)
    try:
        baseline = pool.submit(_baseline, sc, SEED)
        port = free_port()
        zenoh_args = ("--zenoh-port", str(port))
        children.start(
            "logger", "services.logger", "serve", "logger", "--out", str(session_path), *zenoh_args
        )
        children.start(
            "emulator",
            "services.emulator",
            "serve",
            "emulator",
            "pmsm",
            "--drive",
            DRIVE_ID,
            "--mode",
            "lockstep",
            "--duration",
            str(duration),
            "--seed",
            str(SEED),
            "--load-nm",
            str(LOAD_NM),
            "--load-from",
            str(sc.load_from),
            "--load-to",
            str(sc.load_to),
            *zenoh_args,
        )
        # The emulator starts at once (its imports take seconds) and waits for the runtime's token;
        # the runtime starts only once the logger records, so the logger sees the first measurement.
        children.wait_for_line("logger", "recording", READY_TIMEOUT_S)
        children.start(
            "runtime",
            "services.runtime",
            "serve",
            "runtime",
            "--drive",
            DRIVE_ID,
            "--controller",
            label,
            "--store",
            str(store),
            "--speed-rpm",
            str(SPEED_RPM),
            *zenoh_args,
        )
        children.wait_for_line("runtime", "ready", READY_TIMEOUT_S)
        _wait_for_emulator(children, port, int(round(duration / PAPER_A.T_s)))
        children.stop("runtime")
        children.stop("logger")  # closes session.mcap
        print("demo: waiting for the offline PI baseline", flush=True)
        pi = baseline.result(timeout=RUN_TIMEOUT_S)
    finally:
        children.stop_all()
        pool.shutdown(cancel_futures=True)
        for number, handler in previous_handlers.items():
            signal.signal(number, handler)
    session = read_run(session_path, DRIVE_ID)
    # a live session carries no run config: the demo states its scenario
    live = session.result
    live.config.update(scenario=scenario_config(sc), controller_name=label)
    n = int(round(duration / PAPER_A.T_s))
    report = {
        "scenario": {
            "speed_rpm": SPEED_RPM,
            "duration_s": duration,
            "load_nm": LOAD_NM,
            "load_from_s": sc.load_from,
            "load_to_s": sc.load_to,
            "seed": SEED,
            "steady_window_s": list(sc.steady),
        },
        "controller": label,
        "session": {
            "file": str(session_path),
            "measurements": session.messages[Channel.MEASUREMENT],
            "commands": session.messages[Channel.COMMAND],
            "truth_batches": session.messages[Channel.TRUTH],
            "expected_periods": n,
        },
        "loop": _loop_summary(session),
        "metrics": {label: scenario_metrics(live, sc), "PI (offline)": scenario_metrics(pi, sc)},
    }
    plots = write_plots(out, live, pi, label, sc)
    report["plots"] = [str(p) for p in plots]
    report["wall_s"] = time.perf_counter() - started
    (out / "metrics.json").write_text(json.dumps(report, indent=2, default=_json_default))
    (out / "report.md").write_text(_markdown(report))
    return report


def _loop_summary(session: LoggedRun) -> dict[str, Any]:
    emulator = session.statuses.get("emulator")
    runtime = session.statuses.get("runtime")
    summary: dict[str, Any] = {"wall_s": None, "periods_per_s": None, "emulator": None, "runtime": None}
    if emulator is not None:
        wall = emulator.counters.get("wall_s", 0.0)
        summary["wall_s"] = wall
        summary["periods_per_s"] = emulator.counters.get("period", 0.0) / wall if wall > 0 else None
        summary["emulator"] = {
            "state": emulator.state,
            "reason": emulator.reason,
            **emulator.counters,
            "latency_p50_s": emulator.latency_p50,
            "latency_p99_s": emulator.latency_p99,
        }
    if runtime is not None:
        summary["runtime"] = {
            "controller": runtime.controller,
            **runtime.counters,
            "latency_p50_s": runtime.latency_p50,
            "latency_p99_s": runtime.latency_p99,
        }
    return summary


def _json_default(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    raise TypeError(f"not JSON: {value!r}")


def _markdown(report: dict[str, Any]) -> str:
    rows = list(report["metrics"])
    sc = report["scenario"]
    (load_from, load_to), (steady_from, steady_to) = (
        (sc["load_from_s"], sc["load_to_s"]),
        sc["steady_window_s"],
    )
    names = list(next(iter(report["metrics"].values())))
    lines = [
        "# empc demo: paper A's scenario over Zenoh (lockstep)",
        "",
        f"Step to {SPEED_RPM:g} rpm at t = 0, {LOAD_NM:g} Nm load over [{load_from:g}, {load_to:g}) s, "
        f"{report['scenario']['duration_s']:g} s. Controller {report['controller']} in the runtime process, "
        "the PMSM emulator in another, the logger in a third; the PI baseline ran offline on the same "
        f"drive model and seed. SR, TRF and THD over [{steady_from:g}, {steady_to:g}) s.",
        "",
        "| metric | " + " | ".join(rows) + " |",
        "|---|" + "---|" * len(rows),
    ]
    for name in names:
        lines.append(f"| {name} | " + " | ".join(f"{report['metrics'][r][name]:.4g}" for r in rows) + " |")
    s, loop = report["session"], report["loop"]
    lines += [
        "",
        f"Session: {s['file']}: {s['measurements']} measurements, {s['commands']} commands, "
        f"{s['truth_batches']} truth batches (expected {s['expected_periods']} each).",
        f"Loop: {loop['periods_per_s'] or 0:.0f} periods/s over {loop['wall_s'] or 0:.1f} s of wall clock "
        "(lockstep: each period waits for its command).",
        "",
        *[f"![{pathlib.Path(p).stem}]({pathlib.Path(p).name})" for p in report["plots"]],
        "",
    ]
    return "\n".join(lines)


def _raise_interrupt(number: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {number}")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="paper A's scenario over Zenoh: session.mcap + report")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("demo-out"), help="output folder")
    parser.add_argument("--controller", default=DEFAULT_CONTROLLER, help="NAME@VERSION (default: the seed)")
    parser.add_argument("--store", type=pathlib.Path, default=DEFAULT_STORE, help=f"default {DEFAULT_STORE}")
    parser.add_argument("--duration", type=float, default=DURATION_S, help="simulated time (s)")
    parser.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    report = run_demo(args.out, args.controller, args.store, args.duration)
    out = args.out
    print(f"demo: done in {report['wall_s']:.1f} s")
    print(f"demo: session  {out / 'session.mcap'}")
    plots = ", ".join(pathlib.Path(p).name for p in report["plots"])
    print(f"demo: report   {out / 'report.md'}  (metrics.json, {plots})")
    for name, values in report["metrics"].items():
        print(f"demo: {name}: " + ", ".join(f"{k} {v:.3g}" for k, v in values.items()))
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.demo")
    register(parser.add_subparsers(dest="command", required=True))
    sys.exit(_demo(parser.parse_args(["demo", *sys.argv[1:]])))
