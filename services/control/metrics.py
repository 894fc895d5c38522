"""The figures of merit of paper A, Section V–VI and Table 5.

Inputs are SI (speed in rad/s, torque in Nm, current in A, time in s). Outputs are in the units of
paper A's tables, because these functions feed reports: speeds in rpm, ripple and distortion in %,
times in s.

- SR: peak-to-peak speed over a steady-state window (rpm).
- TRF (43): pk-pk(τ_m) / τ_rated · 100 %, τ_m the generated torque T_E + T_R.
- THD: phase-current distortion from an FFT over a whole number of electrical periods,
  harmonics 2 … 40 of the electrical frequency.
- Overshoot and 2 % settling time of a speed step; dip and recovery time under a load step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ._settings import (
    PERIOD_GRID_TOL,
    RECOVERY_FRACTION,
    SETTLING_BAND,
    THD_MAX_ORDER,
    THD_MIN_SPAN_FRACTION,
    UNIFORM_SAMPLING_RTOL,
)
from .params import RPM_PER_RAD_S, TAU_RATED


def steady_window(t: ArrayLike, t_start: float, t_end: float | None = None) -> np.ndarray:
    """Boolean mask of the samples with t_start ≤ t < t_end (t_end = ∞ when None)."""
    t = np.asarray(t, dtype=float)
    mask = t >= t_start
    if t_end is not None:
        mask &= t < t_end
    if not mask.any():
        raise ValueError(f"no sample in the window [{t_start}, {t_end})")
    return mask


def speed_ripple(omega_m: ArrayLike) -> float:
    """SR: peak-to-peak of the speed samples ω_m (rad/s) of a steady-state window, in rpm."""
    omega_m = np.asarray(omega_m, dtype=float)
    return float(np.ptp(omega_m)) * RPM_PER_RAD_S


def torque_ripple_factor(tau_m: ArrayLike, tau_rated: float = TAU_RATED) -> float:
    """TRF (43): pk-pk(τ_m) / τ_rated · 100, in % of the rated torque."""
    tau_m = np.asarray(tau_m, dtype=float)
    return float(np.ptp(tau_m)) / tau_rated * 100.0


@dataclass(frozen=True)
class HarmonicSpectrum:
    """Amplitudes of the harmonics of the electrical frequency f_e in a phase current.

    Attributes
    ----------
    f_e: electrical (fundamental) frequency (Hz).
    orders: harmonic orders 1, 2, …, up to THD_MAX_ORDER or the Nyquist limit.
    amplitudes: peak amplitude of each order (A).
    n_periods: number of whole electrical periods the FFT spans.
    period_error: |span − n_periods/f_e| · f_e, the fraction of one period by which the sample grid
        misses a whole number of periods (0 when the period is a whole number of samples).
    """

    f_e: float
    orders: np.ndarray
    amplitudes: np.ndarray
    n_periods: int
    period_error: float

    @property
    def thd(self) -> float:
        """sqrt(Σ_{h≥2} A_h²) / A_1 · 100, in %."""
        return float(np.sqrt(np.sum(self.amplitudes[1:] ** 2)) / self.amplitudes[0] * 100.0)


def _sample_period(t: np.ndarray) -> float:
    steps = np.diff(t)
    dt = float(np.mean(steps))
    if dt <= 0 or np.max(np.abs(steps - dt)) > UNIFORM_SAMPLING_RTOL * dt:
        raise ValueError("the current must be sampled uniformly in time")
    return dt


def harmonic_spectrum(
    t: ArrayLike, i_phase: ArrayLike, f_e: float, max_order: int = THD_MAX_ORDER
) -> HarmonicSpectrum:
    """Harmonic amplitudes of a phase current over the last whole electrical periods of the record.

    The FFT window spans K electrical periods, K chosen among the spans that fit the record so that
    K/(f_e Δt) is closest to a whole number of samples (the longest such span on ties); then the
    h-th harmonic falls on bin hK and leakage between harmonics vanishes. The fundamental is the
    bin of f_e itself, given by the electrical speed, never the largest peak of the spectrum.
    Orders above the Nyquist frequency of the samples are not returned.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(i_phase, dtype=float)
    if t.shape != x.shape or t.ndim != 1:
        raise ValueError("t and i_phase must be 1-D arrays of the same length")
    if f_e <= 0:
        raise ValueError(f"the electrical frequency must be positive, got {f_e}")
    dt = _sample_period(t)
    samples_per_period = 1.0 / (f_e * dt)
    k_max = int(math.floor(len(x) / samples_per_period + 1e-9))
    if k_max < 1:
        raise ValueError(
            f"the record ({len(x) * dt:.4g} s) is shorter than one electrical period ({1 / f_e:.4g} s)"
        )
    k_min = max(1, int(math.ceil(THD_MIN_SPAN_FRACTION * k_max)))
    candidates = np.arange(k_max, k_min - 1, -1)
    span = candidates * samples_per_period
    error = np.abs(span - np.round(span))
    # the first candidate (the longest span) among those equally close to a whole sample count
    best = int(np.flatnonzero(error <= error.min() + PERIOD_GRID_TOL)[0])
    n_periods = int(candidates[best])
    n_samples = min(int(round(span[best])), len(x))
    spectrum = np.fft.rfft(x[-n_samples:]) * (2.0 / n_samples)
    # strictly below Nyquist: a harmonic on the Nyquist bin has no well-defined amplitude
    top = min(max_order, ((n_samples + 1) // 2 - 1) // n_periods)
    if top < 1:
        raise ValueError("the sampling rate does not resolve the fundamental")
    orders = np.arange(1, top + 1)
    return HarmonicSpectrum(
        f_e=f_e,
        orders=orders,
        amplitudes=np.abs(spectrum[orders * n_periods]),
        n_periods=n_periods,
        period_error=float(error[best] / samples_per_period),
    )


def current_thd(t: ArrayLike, i_phase: ArrayLike, f_e: float, max_order: int = THD_MAX_ORDER) -> float:
    """Phase-current THD (%) over whole electrical periods, harmonics 2 … max_order of f_e (Hz).

    f_e = p ω_m / 2π is the electrical frequency of the operating point.
    """
    return harmonic_spectrum(t, i_phase, f_e, max_order).thd


def _after(t: np.ndarray, omega: np.ndarray, t_step: float) -> tuple[np.ndarray, np.ndarray]:
    mask = t >= t_step
    if not mask.any():
        raise ValueError(f"no sample after t = {t_step}")
    return t[mask], omega[mask]


def overshoot(t: ArrayLike, omega_m: ArrayLike, omega_ref: float, t_step: float = 0.0) -> float:
    """Overshoot of a speed step to ω_ref applied at t_step: max(ω_m − ω_ref, 0) in rpm.

    The step is assumed to be upwards from a lower speed; for a step down pass −ω_m and −ω_ref.
    """
    _, w = _after(np.asarray(t, float), np.asarray(omega_m, float), t_step)
    return max(float(np.max(w)) - omega_ref, 0.0) * RPM_PER_RAD_S


def settling_time(
    t: ArrayLike,
    omega_m: ArrayLike,
    omega_ref: float,
    t_step: float = 0.0,
    omega_0: float = 0.0,
    band: float = SETTLING_BAND,
) -> float:
    """Settling time (s) of a step from ω_0 to ω_ref at t_step: after it, |ω_m − ω_ref| ≤ band·|ω_ref − ω_0|.

    Measured from t_step to the first sample after the last one outside the band; math.inf when the
    response is still outside the band at the end of the record.
    """
    t_after, w = _after(np.asarray(t, float), np.asarray(omega_m, float), t_step)
    outside = np.abs(w - omega_ref) > band * abs(omega_ref - omega_0)
    if not outside.any():
        return 0.0
    last = int(np.flatnonzero(outside)[-1])
    if last == len(w) - 1:
        return math.inf
    return float(t_after[last + 1] - t_step)


@dataclass(frozen=True)
class LoadStepResponse:
    """Speed response to a load torque step.

    Attributes
    ----------
    baseline: mean speed before the step (rad/s).
    dip: largest drop below the baseline while the load is on (rpm).
    recovery_time: from the step to the first sample after the dip's lowest point at which the drop is
        back below RECOVERY_FRACTION of the dip (s); math.inf when it never is while the load is on.
    """

    baseline: float
    dip: float
    recovery_time: float


def load_step_response(
    t: ArrayLike,
    omega_m: ArrayLike,
    t_on: float,
    t_off: float | None = None,
    baseline_window: float = 0.1,
    recovery_fraction: float = RECOVERY_FRACTION,
) -> LoadStepResponse:
    """Dip and recovery of the speed ω_m (rad/s) under a load applied over [t_on, t_off).

    The baseline is the mean speed over the baseline_window seconds before t_on.
    """
    t = np.asarray(t, dtype=float)
    w = np.asarray(omega_m, dtype=float)
    baseline = float(np.mean(w[steady_window(t, t_on - baseline_window, t_on)]))
    on = steady_window(t, t_on, t_off)
    t_load, drop = t[on], baseline - w[on]
    lowest = int(np.argmax(drop))
    dip = float(drop[lowest])
    if dip <= 0.0:
        return LoadStepResponse(baseline=baseline, dip=0.0, recovery_time=0.0)
    back = np.flatnonzero(drop[lowest:] <= recovery_fraction * dip)
    recovery = float(t_load[lowest + back[0]] - t_on) if back.size else math.inf
    return LoadStepResponse(baseline=baseline, dip=dip * RPM_PER_RAD_S, recovery_time=recovery)
