"""The figures of merit of one run, from its SimulationResult (in memory or read back from MCAP).

Every number comes from :mod:`services.control.metrics`; this module only chooses the windows and
signals, the same way for every controller:

- steady window: [STEADY_FROM, end of run), cut at the load's start when a load is applied; for a run
  shorter than 2·STEADY_FROM, its second half; a caller with its own scenario (the demo) may pass its own;
- SR on the measured speed (the FOAW estimate the drive reports, as in paper A), the true-speed ripple
  beside it; TRF on the generated torque τ_m; THD on the true phase-a current;
- overshoot and 2 % settling of the step from standstill at t = 0, over the record before the load;
- dip and recovery of the measured (and true) speed under the load;
- the torque ripple's harmonic amplitudes at the PDOB's orders (2, 6, 12), with each order's
  frequency beside the speed loop's Nyquist frequency 1/(2 T_s): above it, no speed-loop controller
  can act on that harmonic.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from services.control import metrics
from services.control.params import PAPER_A, RPM_PER_RAD_S, TUNED_EMPSC
from services.control.scenarios import STEADY_FROM
from services.control.simulation import SimulationResult

#: Orders of the electrical frequency whose torque amplitude is reported: paper A's PDOB orders
#: (Appendix A) and the tuned EMPSC's.
TORQUE_ORDERS = tuple(sorted(set(PAPER_A.harmonics) | set(TUNED_EMPSC.harmonics)))
#: A command within this of ±i_q_max (A) counts as at the current limit (the clamp makes it exact).
CLAMP_TOL = 1e-9


@dataclass(frozen=True)
class RunMetrics:
    """Report figures of one run; rpm, %, s, Nm as in paper A's tables (None where not applicable).

    Besides the paper's metrics: i_fundamental (A, amplitude of the phase current's fundamental, the
    THD's denominator), speed_mean (rpm, measured, steady window), i_q_mean and i_q_ref_mean
    (A, steady window), clamped (% of the steady periods with i_q_ref at ±i_q_max), full_current_s (s
    from t = 0 until i_q_ref first leaves ±i_q_max: the acceleration at full current), and the same while
    the load is on (load_clamped, load_i_q_mean, load_i_q_ref_mean, load_speed_min): they show when
    the drive, not the controller, sets the numbers (current or voltage limit).
    """

    label: str
    controller: str
    speed_rpm: float
    duration: float
    steady_from: float
    steady_to: float
    SR: float
    SR_true: float
    TRF: float
    THD: float
    i_fundamental: float
    overshoot: float
    overshoot_true: float
    settling: float
    speed_mean: float
    i_q_mean: float
    i_q_ref_mean: float
    clamped: float
    full_current_s: float
    load_nm: float = 0.0
    load_dip: float | None = None
    load_dip_true: float | None = None
    load_recovery: float | None = None
    load_clamped: float | None = None
    load_i_q_mean: float | None = None
    load_i_q_ref_mean: float | None = None
    load_speed_min: float | None = None
    torque_orders: dict[str, dict[str, float | bool]] = field(default_factory=dict)
    oracle: dict | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def _before_load(duration: float, load_from: float | None, load_nm: float) -> float:
    """End (s) of the record before the load: where the steady window and the step's record end."""
    if load_nm and load_from is not None:
        return min(duration, load_from)
    return duration


def _steady(end: float) -> tuple[float, float]:
    start = STEADY_FROM if end >= 2.0 * STEADY_FROM else end / 2.0
    return start, end


def torque_orders(
    result: SimulationResult, window: np.ndarray, f_e: float
) -> dict[str, dict[str, float | bool]]:
    """Amplitude (Nm) of τ_m at TORQUE_ORDERS over the window, each with its frequency and whether it lies
    above the speed loop's Nyquist frequency (there the speed loop cannot see it without aliasing)."""
    nyquist = 0.5 / PAPER_A.T_s
    spectrum = metrics.harmonic_spectrum(result.truth_t[window], result.truth_tau_m[window], f_e,
                                         max_order=max(TORQUE_ORDERS))
    out = {}
    for order in TORQUE_ORDERS:
        frequency = order * f_e
        amplitude = float(spectrum.amplitudes[order - 1]) if order <= len(spectrum.amplitudes) else math.nan
        out[str(order)] = {"hz": frequency, "amplitude": amplitude, "above_nyquist": frequency >= nyquist}
    return out


def _full_current_time(t: np.ndarray, at_limit: np.ndarray) -> float:
    """Time from the step at t = 0 until the command first leaves the current limit (s)."""
    left = np.flatnonzero(~at_limit)
    if left.size == 0:
        return float(t[-1] - t[0])
    return float(t[left[0]] - t[0])


def run_metrics(
    result: SimulationResult,
    label: str = "",
    oracle: dict | None = None,
    steady: tuple[float, float] | None = None,
) -> RunMetrics:
    """The figures of merit of a run (see the module docstring).

    ``steady`` = (start, end) in s replaces the default steady window of SR, TRF, THD, the torque orders
    and the steady means; the step response is judged before the load either way.
    """
    scenario = result.config.get("scenario", {})
    duration = float(scenario.get("duration", result.t[-1] + PAPER_A.T_s))
    load_nm = float(scenario.get("load_nm", 0.0) or 0.0)
    load_from, load_to = scenario.get("load_from"), scenario.get("load_to")
    omega_ref = float(np.nanmedian(result.omega_ref))
    speed_rpm = float(scenario.get("speed_rpm", omega_ref * RPM_PER_RAD_S))
    step_end = _before_load(duration, load_from, load_nm)
    start, end = _steady(step_end) if steady is None else steady
    meas = metrics.steady_window(result.t, start, end)
    true = metrics.steady_window(result.truth_t, start, end)
    f_e = PAPER_A.p * omega_ref / (2.0 * math.pi)
    spectrum = metrics.harmonic_spectrum(result.truth_t[true], result.truth_i_abc[true, 0], f_e)
    at_limit = np.abs(result.i_q_ref) >= PAPER_A.i_q_max - CLAMP_TOL
    # the step response is judged on the record before the load, so the load dip is not "unsettled"
    before = result.t < step_end
    before_true = result.truth_t < step_end
    load = {}
    if load_nm and load_from is not None:
        response = metrics.load_step_response(result.t, result.omega_m, load_from, load_to)
        response_true = metrics.load_step_response(result.truth_t, result.truth_omega_m, load_from, load_to)
        on = metrics.steady_window(result.t, load_from, load_to)
        load = {"load_dip": response.dip, "load_dip_true": response_true.dip,
                "load_recovery": response.recovery_time,
                "load_clamped": float(np.mean(at_limit[on])) * 100.0,
                "load_i_q_mean": float(np.mean(result.i_q[on])),
                "load_i_q_ref_mean": float(np.mean(result.i_q_ref[on])),
                "load_speed_min": float(np.min(result.omega_m[on])) * RPM_PER_RAD_S}
    controller = result.config.get("controller_name") or result.config.get("controller", "")
    return RunMetrics(
        label=label or f"{controller} {speed_rpm:g} rpm",
        controller=controller,
        speed_rpm=speed_rpm,
        duration=duration,
        steady_from=start,
        steady_to=end,
        SR=metrics.speed_ripple(result.omega_m[meas]),
        SR_true=metrics.speed_ripple(result.truth_omega_m[true]),
        TRF=metrics.torque_ripple_factor(result.truth_tau_m[true]),
        THD=spectrum.thd,
        i_fundamental=float(spectrum.amplitudes[0]),
        overshoot=metrics.overshoot(result.t[before], result.omega_m[before], omega_ref),
        overshoot_true=metrics.overshoot(
            result.truth_t[before_true], result.truth_omega_m[before_true], omega_ref),
        settling=metrics.settling_time(result.t[before], result.omega_m[before], omega_ref),
        speed_mean=float(np.mean(result.omega_m[meas])) * RPM_PER_RAD_S,
        i_q_mean=float(np.mean(result.i_q[meas])),
        i_q_ref_mean=float(np.mean(result.i_q_ref[meas])),
        clamped=float(np.mean(at_limit[meas])) * 100.0,
        full_current_s=_full_current_time(result.t, at_limit),
        load_nm=load_nm,
        torque_orders=torque_orders(result, true, f_e),
        oracle=oracle if oracle is not None else result.config.get("oracle"),
        **load,
    )


def json_safe(value: object) -> object:
    """inf/NaN as strings: strict JSON has neither (an unsettled run has settling = inf)."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


# -- tables ----------------------------------------------------------------------------------------

def cell(value: float | str | bool | None, digits: int = 3) -> str:
    """A table cell: '-' for None/NaN, 'inf' for an unsettled time, numbers to ``digits`` significant."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, str):
        return value
    if math.isnan(value):
        return "-"
    if math.isinf(value):
        return "never"
    return f"{value:.{digits}g}"


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


#: Columns of the per-run metrics table: (header, attribute, significant digits).
RUN_COLUMNS = (
    ("run", "label", 0), ("SR rpm (measured)", "SR", 3), ("SR rpm (true)", "SR_true", 2),
    ("TRF %", "TRF", 3), ("THD %", "THD", 3), ("overshoot rpm (meas.)", "overshoot", 3),
    ("overshoot rpm (true)", "overshoot_true", 2), ("settling s", "settling", 3),
    ("load dip rpm", "load_dip", 3), ("load dip rpm (true)", "load_dip_true", 3),
    ("recovery s", "load_recovery", 3), ("steady speed rpm", "speed_mean", 5),
    ("i_q_ref at limit %", "clamped", 3),
)


def metrics_table(runs: list[RunMetrics]) -> str:
    """The metrics of several runs, one row per run, as markdown."""
    rows = [[cell(getattr(r, attr), digits) if digits else getattr(r, attr)
             for _, attr, digits in RUN_COLUMNS] for r in runs]
    return markdown_table([h for h, _, _ in RUN_COLUMNS], rows)


def torque_orders_table(runs: list[RunMetrics]) -> str:
    """τ_m harmonic amplitudes (mNm) per run at TORQUE_ORDERS, with frequency and the Nyquist flag."""
    header = ["run"] + [f"order {n}: Hz / mNm" for n in TORQUE_ORDERS]
    rows = []
    for r in runs:
        row = [r.label]
        for n in TORQUE_ORDERS:
            o = r.torque_orders[str(n)]
            flag = " (> speed-loop Nyquist)" if o["above_nyquist"] else ""
            row.append(f"{o['hz']:.0f} Hz / {o['amplitude'] * 1e3:.3g}{flag}")
        rows.append(row)
    return markdown_table(header, rows)
