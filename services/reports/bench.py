"""``empc bench pmsm``: paper A's Table 5, step test and load test, our numbers beside the paper's.

Runs (one drive, one seed, one frozen ripple calibration for every controller; the plant is never
tuned per controller):

- Table 5: pi, empsc, online-mpc, mpc-eso × 300/1200/2000/3000 rpm, a STEADY_DURATION run each, the
  metrics over [STEADY_FROM, end). The empsc runs are checked against piqp on every period (the oracle).
- the step test: overshoot and 2 % settling of the 2000 rpm run of Table 5 (a step from standstill);
- the load test: 0.1 Nm from 7 s to 9 s at 2000 rpm, 10 s per controller.

A process pool spreads the runs over DEFAULT_WORKERS cores; the explicit law is loaded (or compiled and
cached) once before the pool starts, and each worker reads the cached law file.

The paper's numbers appear only in the columns labelled "paper". The paper's second MPC is MPC-ILC,
which is not implemented here; our MPC-ESO stands beside it as a different MPC baseline, not a
reproduction of it.
"""

from __future__ import annotations

import json
import math
import pathlib
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass

from services.control.metrics import SETTLING_BAND
from services.control.params import PAPER_A
from services.control.scenarios import (
    CONTROLLERS,
    DRIVE_SEED,
    EXPLICIT_CONTROLLERS,
    LOAD_TEST,
    STEADY_DURATION,
    STEP_SPEED_RPM,
    TABLE5_SPEEDS_RPM,
    LawSource,
    Scenario,
    empsc_law,
    make_controller,
)
from services.progress import ProgressBar

from .summary import TORQUE_ORDERS, cell, json_safe, markdown_table, run_metrics

#: Two cores on the reference machine.
DEFAULT_WORKERS = 2
#: --quick: one controller, one speed, a short run (a smoke test of the whole path).
QUICK_CONTROLLERS = ("pi",)
QUICK_SCENARIO = Scenario(speed_rpm=STEP_SPEED_RPM, duration=1.0)

# -- paper A (labelled "paper" wherever shown) -----------------------------------------------------
#: Table 5: metric -> speed (rpm) -> (PI, MPC-ILC, EMPSC).
PAPER_TABLE5 = {
    "SR": {300: (16, 11, 10), 1200: (18, 13, 11), 2000: (21, 12, 9), 3000: (22, 15, 12)},
    "TRF": {300: (32.1, 24.6, 21.8), 1200: (36.2, 25.8, 21.5), 2000: (37.5, 24.5, 22.9),
            3000: (40.7, 26.6, 23.5)},
    "THD": {300: (21.6, 15.4, 13.8), 1200: (23.2, 16.5, 14.5), 2000: (21.1, 16.9, 15.2),
            3000: (22.5, 17.8, 16.1)},
}
PAPER_COLUMNS = ("PI", "MPC-ILC", "EMPSC")
#: Our rows of Table 5 beyond the paper's: what the drive did (not in the paper).
ROW_NAMES = {"speed_mean": "steady speed reached", "clamped": "i_q_ref at ±i_q_max",
             "i_fundamental": "phase-current fundamental (THD's denominator)"}
#: Step to 2000 rpm: (overshoot rpm, settling s), as the paper states them (words where it gives no number).
PAPER_STEP = {
    "PI": ("28", "0.32"), "MPC-ILC": ("> 0 (not given)", "0.28"), "EMPSC": ("0", "fastest (not given)"),
}
#: Load of 0.1 Nm at 2000 rpm: speed fluctuation (rpm).
PAPER_LOAD_DIP = {"PI": 40.0, "MPC-ILC": 28.0, "EMPSC": 20.0}

# -- targets of issue 3 (change versus PI, %) ------------------------------------------------------
TARGETS = {"TRF": -39.0, "THD": -28.0, "load_dip": -50.0}
#: "No overshoot" is judged on the true speed: the measured (FOAW) speed carries ± half its steady
#: ripple of quantisation noise, which is not overshoot. 1 rpm is 0.05 % of the 2000 rpm step.
OVERSHOOT_TOL_RPM = 1.0
#: Controllers compared with PI in the improvement tables.
CHALLENGERS = ("empsc", "empsc-tuned", "online-mpc", "mpc-eso")
#: The controller whose torque harmonics are tabulated against PI's.
HARMONICS_CHALLENGER = "empsc-tuned"
#: A run is limited by the drive when i_q_ref sits at ±i_q_max for more than LIMITED_SHARE of its window
#: with a mean beyond LIMITED_SHARE·i_q_max, one-sided (the controller asks for full current, on
#: average, in one direction), or when its steady speed misses the reference by more than the 2 %
#: settling band. A run at the limits for more than CYCLE_SHARE of its window that is not one-sided is
#: a controller saturating in a limit cycle of its own.
LIMITED_SHARE = 0.5
CYCLE_SHARE = 0.1
LIMITED_SPEED_ERROR = SETTLING_BAND
VOLTAGE_LIMIT_MARGIN = 0.5


@dataclass(frozen=True)
class Job:
    """One run of the bench."""

    test: str  # "table5" or "load"
    controller: str
    scenario: Scenario
    check_online: bool = False


_worker_laws: dict[str, LawSource] = {}


def _law(controller: str) -> LawSource:
    """The controller's explicit law, read once per worker process (the parent made sure it is cached)."""
    if controller not in _worker_laws:
        params, artefact = EXPLICIT_CONTROLLERS[controller]
        _worker_laws[controller] = empsc_law(params, artefact=artefact)
    return _worker_laws[controller]


def run_job(job: Job) -> dict:
    """Simulate one job and return its metrics (plain data: it crosses the process boundary)."""
    from services.control.simulation import run_scenario
    from services.plants import PMSMDrive

    started = time.perf_counter()
    built = make_controller(job.controller, check_online=job.check_online,
                            law=_law(job.controller) if job.controller in EXPLICIT_CONTROLLERS else None)
    s = job.scenario
    result = run_scenario(built.controller, PMSMDrive(seed=DRIVE_SEED), s.speed_rpm, s.duration, s.load_nm,
                          s.load_from, s.load_to)
    result.config.update(controller_name=built.name, controller_label=built.label)
    oracle = built.oracle.summary() if built.oracle is not None else None
    m = run_metrics(result, label=f"{job.controller} {s.speed_rpm:g} rpm", oracle=oracle)
    return {"job": asdict(job), "metrics": m.to_dict(), "label": built.label, "law_origin": built.law_origin,
            "wall_s": time.perf_counter() - started, "ripple": result.config["drive"]["ripple"]}


def jobs_for(quick: bool) -> list[Job]:
    """The bench's runs, longest first (so the pool's last jobs are short)."""
    if quick:
        return [Job("table5", c, QUICK_SCENARIO, c in EXPLICIT_CONTROLLERS) for c in QUICK_CONTROLLERS]
    load = [Job("load", c, LOAD_TEST) for c in CONTROLLERS]
    table5 = [Job("table5", c, Scenario(v, STEADY_DURATION), c in EXPLICIT_CONTROLLERS)
              for c in CONTROLLERS for v in TABLE5_SPEEDS_RPM]
    return load + table5


def change(ours: float | None, base: float | None) -> float | None:
    """Relative change of ``ours`` against ``base`` in % (negative: ours is lower)."""
    if ours is None or base is None or base == 0 or not math.isfinite(ours) or not math.isfinite(base):
        return None
    return (ours / base - 1.0) * 100.0


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:+.0f} %"


def _verdict(value: float | None, target: float) -> str:
    if value is None:
        return "-"
    return "met" if value <= target else f"MISSED ({value:+.0f} % vs {target:+.0f} %)"


# -- tables ----------------------------------------------------------------------------------------

def table5(results: dict[tuple[str, str, float], dict]) -> str:
    """Table 5: ours (all controllers) beside the paper's three columns, one row per metric and speed."""
    controllers = [c for c in CONTROLLERS if any(k[1] == c for k in results)]
    header = ["metric", "rpm"] + [f"ours {c}" for c in controllers] + [f"paper {p}" for p in PAPER_COLUMNS]
    rows = []
    for metric, unit in (("SR", "rpm pk-pk"), ("TRF", "% rated"), ("THD", "%"), ("i_fundamental", "A"),
                         ("speed_mean", "rpm"), ("clamped", "%")):
        for v in TABLE5_SPEEDS_RPM:
            if not any(("table5", c, v) in results for c in controllers):
                continue
            row = [f"{ROW_NAMES.get(metric, metric)} ({unit})", f"{v:g}"]
            for c in controllers:
                r = results.get(("table5", c, v))
                if r is None:
                    row.append("-")
                elif metric == "SR":
                    row.append(f"{cell(r['SR'])} (true {cell(r['SR_true'], 2)})")
                else:
                    row.append(cell(r[metric], 4 if metric == "speed_mean" else 3))
            paper = PAPER_TABLE5.get(metric)
            row += [f"{x:g}" for x in paper[int(v)]] if paper else ["-"] * len(PAPER_COLUMNS)
            rows.append(row)
    return markdown_table(header, rows)


def improvement_table(results: dict[tuple[str, str, float], dict]) -> str:
    """Change of SR, TRF and THD against PI at each speed, ours beside the paper's EMPSC, with verdicts."""
    header = ["controller", "rpm", "SR ours", "SR paper EMPSC", "TRF ours", "TRF paper EMPSC",
              "TRF target −39 %", "THD ours", "THD paper EMPSC", "THD target −28 %"]
    rows = []
    for c in CHALLENGERS:
        for v in TABLE5_SPEEDS_RPM:
            base, r = results.get(("table5", "pi", v)), results.get(("table5", c, v))
            if base is None or r is None:
                continue
            paper = {k: PAPER_TABLE5[k][int(v)] for k in PAPER_TABLE5}
            d = {k: change(r[k], base[k]) for k in ("SR", "TRF", "THD")}
            p = {k: change(paper[k][2], paper[k][0]) for k in ("SR", "TRF", "THD")}
            rows.append([c, f"{v:g}", _pct(d["SR"]), _pct(p["SR"]), _pct(d["TRF"]), _pct(p["TRF"]),
                         _verdict(d["TRF"], TARGETS["TRF"]), _pct(d["THD"]), _pct(p["THD"]),
                         _verdict(d["THD"], TARGETS["THD"])])
    return markdown_table(header, rows)


def step_table(results: dict[tuple[str, str, float], dict]) -> str:
    """The step to 2000 rpm: overshoot (measured and true) and settling, with the paper's and the targets."""
    pi = results.get(("table5", "pi", STEP_SPEED_RPM))
    header = ["controller", "overshoot rpm (measured)", "overshoot rpm (true)", "settling s (2 %)",
              "s at full current from t = 0", "no overshoot (true ≤ 1 rpm)", "settles faster than PI"]
    rows = []
    for c in CONTROLLERS:
        r = results.get(("table5", c, STEP_SPEED_RPM))
        if r is None:
            continue
        if c == "pi" or pi is None:
            faster = "-"
        elif r["settling"] < pi["settling"]:
            faster = "met"
        else:
            faster = f"MISSED ({r['settling']:.3g} s vs {pi['settling']:.3g} s)"
        flat = r["overshoot_true"] <= OVERSHOOT_TOL_RPM
        rows.append([c, cell(r["overshoot"]), cell(r["overshoot_true"], 2), cell(r["settling"]),
                     cell(r.get("full_current_s")),
                     "met" if flat else f"MISSED ({r['overshoot_true']:.2g} rpm)", faster])
    rows += [[f"paper {k}", v[0], "-", v[1], "-", "-", "-"] for k, v in PAPER_STEP.items()]
    return markdown_table(header, rows)


def step_notes(results: dict[tuple[str, str, float], dict]) -> list[str]:
    """Where the current limit, not the controller, sets the settling time (measured)."""
    runs = {c: results[("table5", c, STEP_SPEED_RPM)] for c in CONTROLLERS
            if ("table5", c, STEP_SPEED_RPM) in results}
    bound = {c: r for c, r in runs.items() if r["settling"] <= r["full_current_s"] + PAPER_A.T_s}
    if not bound:
        return []
    return [f"{', '.join(bound)}: within the 2 % band after {_span(bound, 'settling', 3)} s, while still "
            f"accelerating at ±{PAPER_A.i_q_max:g} A (full current for {_span(bound, 'full_current_s', 3)} s "
            "from t = 0): the current limit sets the settling time, and no controller can settle faster "
            "than the drive's full-current acceleration allows."]


def load_table(results: dict[tuple[str, str, float], dict]) -> str:
    """The load test: dip and recovery, change against PI, beside the paper's fluctuations."""
    pi = results.get(("load", "pi", LOAD_TEST.speed_rpm))
    header = ["controller", "dip rpm (measured)", "dip rpm (true)", "recovery s", "dip vs PI", "target −50 %"]
    rows = []
    for c in CONTROLLERS:
        r = results.get(("load", c, LOAD_TEST.speed_rpm))
        if r is None:
            continue
        d = None if c == "pi" or pi is None else change(r["load_dip"], pi["load_dip"])
        rows.append([c, cell(r["load_dip"]), cell(r["load_dip_true"]), cell(r["load_recovery"]), _pct(d),
                     "-" if c == "pi" else _verdict(d, TARGETS["load_dip"])])
    for k, v in PAPER_LOAD_DIP.items():
        versus = _pct(change(v, PAPER_LOAD_DIP["PI"])) if k != "PI" else "-"
        rows.append([f"paper {k}", f"{v:g}", "-", "-", versus, "-"])
    return markdown_table(header, rows)


def harmonics_table(results: dict[tuple[str, str, float], dict],
                    challenger: str = HARMONICS_CHALLENGER) -> str:
    """τ_m amplitude at the PDOB's orders, PI vs the challenger, each order's frequency against the speed
    loop's Nyquist frequency: the measurement behind "where physics says no"."""
    nyquist = 0.5 / PAPER_A.T_s
    header = ["rpm", "order", "Hz", f"≥ Nyquist {nyquist:.0f} Hz", "PI mNm", f"{challenger} mNm", "change"]
    rows = []
    for v in TABLE5_SPEEDS_RPM:
        base, r = results.get(("table5", "pi", v)), results.get(("table5", challenger, v))
        if base is None or r is None:
            continue
        for n in TORQUE_ORDERS:
            b, o = base["torque_orders"][str(n)], r["torque_orders"][str(n)]
            rows.append([f"{v:g}", str(n), f"{b['hz']:.0f}", "yes" if b["above_nyquist"] else "no",
                         cell(b["amplitude"] * 1e3), cell(o["amplitude"] * 1e3),
                         _pct(change(o["amplitude"], b["amplitude"]))])
    return markdown_table(header, rows)


def _span(runs: dict[str, dict], key: str, digits: int) -> str:
    values = [r[key] for r in runs.values()]
    low, high = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return low if low == high else f"{low}–{high}"


def _limit_note(what: str, v: float, runs: dict[str, dict], keys: tuple[str, ...]) -> str:
    """One line: the measured speed and currents of the runs the drive limits, and why."""
    speed_name, speed_key, clamped_key, i_q_key, _ = keys
    i_q_max = max(r[i_q_key] for r in runs.values())
    cause = (f"commanding the full current and getting less means the current loop has run out of voltage "
             f"(SV-PWM linear limit u_DC/√3 = {PAPER_A.V_dc / math.sqrt(3.0):.1f} V)"
             if i_q_max < PAPER_A.i_q_max - VOLTAGE_LIMIT_MARGIN else "the current limit holds the drive")
    return (f"- {what} ({', '.join(runs)}): {speed_name} {_span(runs, speed_key, 0)} rpm against {v:g} rpm, "
            f"i_q_ref at ±{PAPER_A.i_q_max:g} A for {_span(runs, clamped_key, 0)} % of the window, measured "
            f"i_q {_span(runs, i_q_key, 2)} A: {cause}. The drive sets these numbers; no speed "
            "controller can change them.")


def _cycle_note(what: str, runs: dict[str, dict], keys: tuple[str, ...], pi_holds: bool) -> str:
    """One line: runs at the current limits in both directions, i.e. the controller's own limit cycle."""
    _, _, clamped_key, _, ref_key = keys
    return (f"- {what} ({', '.join(runs)}): i_q_ref at ±{PAPER_A.i_q_max:g} A for "
            f"{_span(runs, clamped_key, 0)} % of the window with a mean of {_span(runs, ref_key, 2)} A: "
            "a limit cycle between the current limits, the controller's doing"
            + (", not the drive's: PI holds the same speed without it." if pi_holds else "."))


def limit_lines(results: dict[tuple[str, str, float], dict]) -> list[str]:
    """Where the drive, not the controller, sets the numbers, and where a controller saturates itself."""
    steady = ("steady speed", "speed_mean", "clamped", "i_q_mean", "i_q_ref_mean")
    loaded = ("lowest speed under load", "load_speed_min", "load_clamped", "load_i_q_mean",
              "load_i_q_ref_mean")
    tests = (("table5", TABLE5_SPEEDS_RPM, steady), ("load", (LOAD_TEST.speed_rpm,), loaded))
    lines = []
    for test, speeds, keys in tests:
        for v in speeds:
            runs = {c: results[(test, c, v)] for c in CONTROLLERS if (test, c, v) in results}
            _, speed_key, clamped_key, _, ref_key = keys
            drive, cycle = {}, {}
            for c, r in runs.items():
                if r.get(ref_key) is None:
                    continue
                one_sided = (r[clamped_key] > LIMITED_SHARE * 100.0
                             and abs(r[ref_key]) >= LIMITED_SHARE * PAPER_A.i_q_max)
                off_speed = test == "table5" and abs(r[speed_key] / v - 1.0) > LIMITED_SPEED_ERROR
                if one_sided or off_speed:
                    drive[c] = r
                elif r[clamped_key] > CYCLE_SHARE * 100.0:
                    cycle[c] = r
            if drive:
                lines.append(_limit_note(f"{test} {v:g} rpm", v, drive, keys))
            if cycle:
                pi_holds = "pi" in runs and "pi" not in drive and "pi" not in cycle
                lines.append(_cycle_note(f"{test} {v:g} rpm", cycle, keys, pi_holds))
    return lines


def oracle_lines(results: dict[tuple[str, str, float], dict]) -> list[str]:
    lines = []
    for (test, c, v), r in sorted(results.items()):
        o = r.get("oracle")
        if o:
            verdict = "agree" if o["agree"] else "DISAGREE"
            lines.append(f"- {c} {v:g} rpm ({test}): explicit vs piqp over {o['periods']} periods, "
                         f"worst |Δ| = {o['worst_abs_diff']:.3g} A, {verdict} to {o['tolerance']:g}")
    return lines


def run_bench(quick: bool = False, workers: int = DEFAULT_WORKERS,
              out: pathlib.Path | None = pathlib.Path("out/bench")) -> dict:
    """Run the bench, print the tables, write table5.md and bench.json into ``out``; return the results."""
    started = time.perf_counter()
    jobs = jobs_for(quick)
    for name in sorted({j.controller for j in jobs} & set(EXPLICIT_CONTROLLERS)):
        params, artefact = EXPLICIT_CONTROLLERS[name]
        source = empsc_law(params, report=print, artefact=artefact)  # compile and cache before the workers
        print(f"{name} law: {source.label} from {source.origin}")
    total = sum(j.scenario.duration for j in jobs)
    bar = ProgressBar(f"bench pmsm ({len(jobs)} runs, {workers} workers)", total)
    results: dict[tuple[str, str, float], dict] = {}
    raw = []
    failures: list[str] = []
    done = 0.0
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_job, j): j for j in jobs}
        for future in as_completed(futures):
            job = futures[future]
            try:
                outcome = future.result()
            except Exception as error:  # one failed run is reported in the tables, not fatal to the rest
                failures.append(f"- {job.test} {job.controller} {job.scenario.speed_rpm:g} rpm: "
                                f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}")
                done += job.scenario.duration
                continue
            raw.append(outcome)
            results[(job.test, job.controller, job.scenario.speed_rpm)] = outcome["metrics"]
            done += job.scenario.duration
            bar.update(done, note=f"simulated s, last {job.controller} {job.scenario.speed_rpm:g} rpm")
    bar.close(done, "simulated s")
    sections = [
        ("Table 5: steady state (ours beside paper A's)", table5(results),
         ["SR: pk-pk of the measured (FOAW) speed over the steady window, the true-speed pk-pk in brackets. "
          "TRF: pk-pk of the generated torque / 0.0955 Nm. THD: true phase-a current, orders 2–40.",
          "paper MPC-ILC is not implemented here; our mpc-eso is a different MPC baseline beside it.",
          "THD divides by the fundamental of the phase current (its row): unloaded, that is only the "
          "friction current F·ω/K_t, so a few mA of ripple current make a large THD at low speed."]),
        ("Change against PI (negative is better)", improvement_table(results), []),
        ("Step from standstill to 2000 rpm", step_table(results), step_notes(results)),
        ("Load 0.1 Nm from 7 s to 9 s at 2000 rpm", load_table(results),
         ["dip: largest drop of the speed below its pre-load mean while the load is on; "
          "recovery: back within 10 % of the dip."]),
        (f"Torque ripple at the PDOB's orders, PI vs {HARMONICS_CHALLENGER}", harmonics_table(results),
         [f"The speed loop samples at {1 / PAPER_A.T_s:.0f} Hz; a harmonic at or above its Nyquist frequency "
          f"({0.5 / PAPER_A.T_s:.0f} Hz) aliases in the measured speed, and no speed-loop controller can "
          "cancel it: its change in this table is what physics allows there."]),
    ]
    limits = limit_lines(results)
    none = "No run reached the drive's current or voltage limit, and none saturated in a limit cycle."
    sections.append(("Where physics says no: the drive's limits (and saturating controllers), measured",
                     "\n".join(limits) or none, []))
    if failures:
        sections.append(("Runs that failed (their cells are '-')", "\n".join(failures), []))
    oracle = oracle_lines(results)
    if oracle:
        sections.append(("Oracle: explicit law vs online piqp on every period", "\n".join(oracle), []))
    text_parts = [f"# empc bench pmsm{' --quick' if quick else ''}"]
    for title, table, notes in sections:
        text_parts += [f"## {title}", table] + notes
    wall = time.perf_counter() - started
    ripple = raw[0]["ripple"] if raw else {}
    text_parts.append(f"Drive seed {DRIVE_SEED}, ripple (frozen calibration, same for every controller): "
                      f"`{json.dumps(ripple)}`. {len(jobs)} runs, {total:g} s simulated, {wall:.0f} s wall "
                      f"on {workers} workers. Command: `empc bench pmsm{' --quick' if quick else ''}`.")
    text = "\n\n".join(text_parts) + "\n"
    print(text)
    files = []
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        name = "table5-quick" if quick else "table5"
        (out / f"{name}.md").write_text(text)
        (out / f"{name}.json").write_text(json.dumps(
            {"runs": [json_safe(r) for r in raw], "failures": failures, "wall_s": wall, "quick": quick},
            indent=2))
        files = [out / f"{name}.md", out / f"{name}.json"]
    return {"results": results, "markdown": text, "files": files, "wall_s": wall, "failures": failures}

