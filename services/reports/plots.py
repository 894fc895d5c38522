"""PNG plots comparing runs side by side: speed, torque, i_q and the phase-current spectrum.

Each figure has one column per run (shared y axis, so the ripple is compared at the same scale):
the top row is the whole run, the bottom row a zoom on a few electrical periods of the steady window,
where the ripple is visible. rpm only here, for the reader; the data stay SI.
"""

from __future__ import annotations

import math
import pathlib

import matplotlib

matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from services.control import metrics  # noqa: E402
from services.control.params import PAPER_A, RPM_PER_RAD_S  # noqa: E402
from services.control.simulation import SimulationResult  # noqa: E402

from .summary import RunMetrics  # noqa: E402

#: Electrical periods shown in the zoom, and the shortest zoom (s) at low speed.
ZOOM_PERIODS = 6
ZOOM_MIN_S = 0.02
#: Time shown before and after the load window (s).
LOAD_MARGIN_S = 0.3
#: Points drawn per full-run trace (the truth has 20 kHz samples; more would only slow the plot down).
MAX_POINTS = 20_000
COLUMN_WIDTH_IN = 4.0
ROW_HEIGHT_IN = 2.6
DPI = 110


def _stride(n: int) -> int:
    return max(1, n // MAX_POINTS)


def _zoom(result: SimulationResult, m: RunMetrics) -> tuple[float, float]:
    """A window of ZOOM_PERIODS electrical periods ending at the end of the steady window."""
    omega_ref = float(np.nanmedian(result.omega_ref))
    f_e = PAPER_A.p * omega_ref / (2.0 * math.pi)
    span = max(ZOOM_PERIODS / f_e if f_e > 0 else ZOOM_MIN_S, ZOOM_MIN_S)
    end = m.steady_to
    return max(m.steady_from, end - span), end


def _figure(n_runs: int, rows: int = 2) -> tuple[plt.Figure, np.ndarray]:
    fig, axes = plt.subplots(rows, n_runs, figsize=(COLUMN_WIDTH_IN * n_runs, ROW_HEIGHT_IN * rows),
                             squeeze=False, sharey="row")
    return fig, axes


def _save(fig: plt.Figure, path: pathlib.Path) -> pathlib.Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _load_span(result: SimulationResult) -> tuple[float, float] | None:
    """The load window with LOAD_MARGIN_S either side, or None for a run without a load."""
    s = result.config.get("scenario", {})
    if not s.get("load_nm") or s.get("load_from") is None:
        return None
    end = s.get("load_to") if s.get("load_to") is not None else s.get("duration", result.t[-1])
    return s["load_from"] - LOAD_MARGIN_S, end + LOAD_MARGIN_S


def plot_speed(runs: list[tuple[SimulationResult, RunMetrics]], path: pathlib.Path) -> pathlib.Path:
    """Measured (FOAW) and true speed, and the reference (rpm); a third row around the load, if any."""
    loaded = any(_load_span(r) is not None for r, _ in runs)
    fig, axes = _figure(len(runs), rows=3 if loaded else 2)
    for j, (r, m) in enumerate(runs):
        s, st = _stride(len(r.t)), _stride(len(r.truth_t))
        top, bottom = axes[0, j], axes[1, j]
        top.plot(r.t[::s], r.omega_m[::s] * RPM_PER_RAD_S, lw=0.6, label="measured (FOAW)")
        top.plot(r.truth_t[::st], r.truth_omega_m[::st] * RPM_PER_RAD_S, lw=0.6, label="true")
        top.plot(r.t[::s], r.omega_ref[::s] * RPM_PER_RAD_S, "k--", lw=0.6, label="reference")
        top.set_title(m.label, fontsize=9)
        a, b = _zoom(r, m)
        w, wt = (r.t >= a) & (r.t < b), (r.truth_t >= a) & (r.truth_t < b)
        bottom.step(r.t[w], r.omega_m[w] * RPM_PER_RAD_S, where="post", lw=0.7, label="measured (FOAW)")
        bottom.plot(r.truth_t[wt], r.truth_omega_m[wt] * RPM_PER_RAD_S, lw=0.7, label="true")
        bottom.set_title(f"steady: SR {m.SR:.3g} rpm measured, {m.SR_true:.2g} rpm true", fontsize=8)
        bottom.set_xlabel("t (s)")
        span = _load_span(r)
        if span is not None:
            w, wt = (r.t >= span[0]) & (r.t < span[1]), (r.truth_t >= span[0]) & (r.truth_t < span[1])
            st = _stride(int(wt.sum()))
            axes[2, j].plot(r.t[w], r.omega_m[w] * RPM_PER_RAD_S, lw=0.6, label="measured (FOAW)")
            t_true, w_true = r.truth_t[wt][::st], r.truth_omega_m[wt][::st]
            axes[2, j].plot(t_true, w_true * RPM_PER_RAD_S, lw=0.6, label="true")
            axes[2, j].set_title(f"load {m.load_nm:g} Nm: dip {m.load_dip:.3g} rpm", fontsize=8)
            axes[2, j].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("speed (rpm)")
    axes[1, 0].set_ylabel("speed (rpm), zoom")
    if loaded:
        axes[2, 0].set_ylabel("speed (rpm), load")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def plot_torque(runs: list[tuple[SimulationResult, RunMetrics]], path: pathlib.Path) -> pathlib.Path:
    """Generated torque τ_m (mNm), ripple included."""
    fig, axes = _figure(len(runs))
    for j, (r, m) in enumerate(runs):
        st = _stride(len(r.truth_t))
        axes[0, j].plot(r.truth_t[::st], r.truth_tau_m[::st] * 1e3, lw=0.5)
        axes[0, j].set_title(m.label, fontsize=9)
        a, b = _zoom(r, m)
        wt = (r.truth_t >= a) & (r.truth_t < b)
        axes[1, j].plot(r.truth_t[wt], r.truth_tau_m[wt] * 1e3, lw=0.7)
        axes[1, j].set_title(f"steady: TRF {m.TRF:.3g} % of rated", fontsize=8)
        axes[1, j].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("τ_m (mNm)")
    axes[1, 0].set_ylabel("τ_m (mNm), zoom")
    return _save(fig, path)


def plot_iq(runs: list[tuple[SimulationResult, RunMetrics]], path: pathlib.Path) -> pathlib.Path:
    """Measured i_q and the speed loop's command i_q_ref (A)."""
    fig, axes = _figure(len(runs))
    for j, (r, m) in enumerate(runs):
        s = _stride(len(r.t))
        axes[0, j].plot(r.t[::s], r.i_q[::s], lw=0.5, label="i_q measured")
        axes[0, j].plot(r.t[::s], r.i_q_ref[::s], lw=0.5, label="i_q_ref")
        axes[0, j].set_title(m.label, fontsize=9)
        a, b = _zoom(r, m)
        w = (r.t >= a) & (r.t < b)
        axes[1, j].step(r.t[w], r.i_q[w], where="post", lw=0.7, label="i_q measured")
        axes[1, j].step(r.t[w], r.i_q_ref[w], where="post", lw=0.7, label="i_q_ref")
        axes[1, j].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("i_q (A)")
    axes[1, 0].set_ylabel("i_q (A), zoom")
    axes[0, 0].legend(fontsize=7)
    return _save(fig, path)


def plot_spectrum(runs: list[tuple[SimulationResult, RunMetrics]], path: pathlib.Path) -> pathlib.Path:
    """Harmonic amplitudes of the true phase-a current over the steady window, orders 1 … 40 (log scale)."""
    fig, axes = _figure(len(runs), rows=1)
    for j, (r, m) in enumerate(runs):
        window = (r.truth_t >= m.steady_from) & (r.truth_t < m.steady_to)
        f_e = PAPER_A.p * float(np.nanmedian(r.omega_ref)) / (2.0 * math.pi)
        spectrum = metrics.harmonic_spectrum(r.truth_t[window], r.truth_i_abc[window, 0], f_e)
        ax = axes[0, j]
        ax.bar(spectrum.orders, np.maximum(spectrum.amplitudes, 1e-9), width=0.8)
        ax.set_yscale("log")
        ax.set_title(f"{m.label}: THD {m.THD:.3g} %", fontsize=9)
        ax.set_xlabel(f"harmonic order of f_e = {f_e:.0f} Hz")
    axes[0, 0].set_ylabel("phase-a current amplitude (A)")
    return _save(fig, path)


PLOTS = {"speed": plot_speed, "torque": plot_torque, "iq": plot_iq, "spectrum": plot_spectrum}


def plot_runs(runs: list[tuple[SimulationResult, RunMetrics]], folder: pathlib.Path) -> list[pathlib.Path]:
    """All plots of PLOTS into folder/<name>.png."""
    folder.mkdir(parents=True, exist_ok=True)
    return [plot(runs, folder / f"{name}.png") for name, plot in PLOTS.items()]
