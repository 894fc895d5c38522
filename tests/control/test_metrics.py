"""Known-answer tests of the paper A metrics on synthetic signals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.control import metrics
from services.control._settings import SETTLING_BAND
from services.control.params import RPM_PER_RAD_S, TAU_RATED

DT = 50e-6  # the current-loop rate of the drive
RPM = 1.0 / RPM_PER_RAD_S


def _electrical_hz(rpm: float, p: int = 5) -> float:
    return rpm / 60.0 * p


def test_speed_ripple_is_peak_to_peak_in_rpm():
    t = np.arange(0, 0.1, 0.5e-3)
    omega = 2000 * RPM + 10 * RPM * np.sin(2 * np.pi * 50 * t + 0.3)
    assert metrics.speed_ripple(omega) == pytest.approx(20.0, abs=0.01)


def test_torque_ripple_factor_is_pk_pk_over_rated_torque():
    t = np.arange(0, 0.1, DT)
    tau = 0.05 + 0.01 * np.sin(2 * np.pi * 333.3 * t) - 0.005 * np.cos(2 * np.pi * 1000 * t)
    assert TAU_RATED == pytest.approx(0.0955, abs=1e-4)
    expected = np.ptp(tau) / TAU_RATED * 100
    assert metrics.torque_ripple_factor(tau) == pytest.approx(expected, rel=1e-12)
    square = np.where(np.sin(2 * np.pi * 100 * t) >= 0, 0.06, 0.04)
    assert metrics.torque_ripple_factor(square) == pytest.approx(0.02 / TAU_RATED * 100, rel=1e-12)


@pytest.mark.parametrize("rpm", [300, 1200, 2000, 3000])
def test_thd_of_sine_with_5th_and_7th_harmonics(rpm):
    f_e = _electrical_hz(rpm)
    t = np.arange(0, 0.25, DT)
    w = 2 * np.pi * f_e
    # DC offset and a 45th harmonic must not count: THD is harmonics 2..40 over the fundamental.
    i = 0.3 + 2.0 * np.sin(w * t) + 0.4 * np.sin(5 * w * t + 1.0) + 0.2 * np.cos(7 * w * t)
    i += 0.5 * np.sin(45 * w * t) if 45 * f_e < 0.5 / DT else 0.0
    spectrum = metrics.harmonic_spectrum(t, i, f_e)
    assert spectrum.period_error == pytest.approx(0.0, abs=1e-9)
    assert spectrum.amplitudes[0] == pytest.approx(2.0, rel=1e-9)
    assert metrics.current_thd(t, i, f_e) == pytest.approx(math.hypot(0.2, 0.1) * 100, rel=1e-9)


def test_thd_window_spans_whole_periods_and_ignores_the_start():
    f_e = _electrical_hz(2000)
    t = np.arange(0, 0.1, DT)
    w = 2 * np.pi * f_e
    # A transient in the first 10 ms must not leak into the spectrum of the last whole periods.
    i = np.sin(w * t) + 0.1 * np.sin(3 * w * t) + np.where(t < 0.01, 5 * np.exp(-t / 0.002), 0.0)
    spectrum = metrics.harmonic_spectrum(t[t >= 0.02], i[t >= 0.02], f_e)
    assert spectrum.n_periods == 13  # 80 ms of a 6 ms period
    assert spectrum.thd == pytest.approx(10.0, rel=1e-9)


def test_thd_uses_the_given_fundamental_not_the_largest_peak():
    f_e = 100.0
    t = np.arange(0, 0.2, DT)
    i = 0.5 * np.sin(2 * np.pi * f_e * t) + 1.0 * np.sin(2 * np.pi * 2 * f_e * t)
    assert metrics.current_thd(t, i, f_e) == pytest.approx(200.0, rel=1e-9)


def test_thd_harmonics_above_nyquist_are_not_counted():
    f_e = 250.0
    t = np.arange(0, 0.2, 1e-3 / 12)  # 12 kHz: harmonics up to order 23 resolvable
    spectrum = metrics.harmonic_spectrum(t, np.sin(2 * np.pi * f_e * t), f_e)
    assert spectrum.orders[-1] == 23


@settings(max_examples=60, deadline=None)
@given(
    f_e=st.floats(20.0, 240.0),  # the 40th harmonic below the 10 kHz Nyquist
    amplitudes=st.lists(st.floats(0.0, 0.3), min_size=39, max_size=39),
    phases=st.lists(st.floats(0.0, 2 * np.pi), min_size=40, max_size=40),
)
def test_thd_equals_harmonic_ratio_for_any_frequency(f_e, amplitudes, phases):
    t = np.arange(0, 0.3, DT)
    w = 2 * np.pi * f_e
    i = 1.5 * np.sin(w * t + phases[0])
    for order, (amp, phase) in enumerate(zip(amplitudes, phases[1:], strict=True), start=2):
        i += amp * np.sin(order * w * t + phase)
    expected = math.sqrt(sum(a * a for a in amplitudes)) / 1.5 * 100
    spectrum = metrics.harmonic_spectrum(t, i, f_e)
    assert spectrum.period_error < 0.02
    # off-grid frequencies leak at most a fraction of one bin: a loose but meaningful bound
    assert spectrum.thd == pytest.approx(expected, abs=0.05 + 0.01 * expected)


def test_thd_rejects_irregular_sampling_and_short_records():
    t = np.cumsum(np.full(1000, DT))
    t[500:] += DT / 2
    with pytest.raises(ValueError, match="uniformly"):
        metrics.current_thd(t, np.sin(t), 100.0)
    t = np.arange(0, 0.005, DT)
    with pytest.raises(ValueError, match="shorter than one electrical period"):
        metrics.current_thd(t, np.sin(t), 100.0)


def _ramp_and_hold(ref: float, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """A ramp to ref + delta in 0.1 s, then an exponential return to ref (τ = 20 ms)."""
    t = np.arange(0, 1.0, 0.5e-3)
    ramp = (ref + delta) * t / 0.1
    hold = ref + delta * np.exp(-(t - 0.1) / 0.02)
    return t, np.where(t < 0.1, ramp, hold)


def test_overshoot_of_ramp_and_hold():
    ref = 2000 * RPM
    t, omega = _ramp_and_hold(ref, 28 * RPM)
    assert metrics.overshoot(t, omega, ref) == pytest.approx(28.0, rel=1e-9)
    t, omega = _ramp_and_hold(ref, -5 * RPM)
    assert metrics.overshoot(t, omega, ref) == 0.0


def test_settling_time_of_first_order_step():
    ref, tau = 2000 * RPM, 0.05
    t = np.arange(0, 1.0, 0.5e-4)
    omega = ref * (1 - np.exp(-(t - 0.1).clip(0) / tau))
    expected = tau * math.log(1 / SETTLING_BAND)  # 2 % band: e^{-t/τ} = 0.02
    assert metrics.settling_time(t, omega, ref, t_step=0.1) == pytest.approx(expected, abs=1e-4)


def test_settling_time_counts_the_last_exit_from_the_band():
    ref = 2000 * RPM
    t, omega = _ramp_and_hold(ref, 100 * RPM)  # 100 rpm > 40 rpm band: settles when delta·e^{-x/τ} = 40
    expected = 0.1 + 0.02 * math.log(100 / 40)
    assert metrics.settling_time(t, omega, ref) == pytest.approx(expected, abs=1e-3)
    assert metrics.settling_time(t[:230], omega[:230], ref) == math.inf


def test_load_step_dip_and_recovery_of_a_triangle():
    t = np.arange(0, 2.0, 0.5e-3)
    base, dip = 2000 * RPM, 20 * RPM
    drop = np.interp(t, [0, 1.0, 1.01, 1.11, 2.0], [0, 0, dip, 0, 0])
    response = metrics.load_step_response(t, base - drop, t_on=1.0, t_off=1.5)
    assert response.baseline == pytest.approx(base)
    assert response.dip == pytest.approx(20.0, rel=1e-9)
    # the drop is back at 10 % of the dip at 0.01 + 0.9·0.1 s after the step
    assert response.recovery_time == pytest.approx(0.1, abs=1e-3)


def test_load_step_that_never_recovers_and_one_that_never_dips():
    t = np.arange(0, 2.0, 0.5e-3)
    w = 2000 * RPM - np.where(t >= 1.0, 10 * RPM, 0.0)
    response = metrics.load_step_response(t, w, t_on=1.0)
    assert response.dip == pytest.approx(10.0) and response.recovery_time == math.inf
    flat = metrics.load_step_response(t, np.full_like(t, 100.0), t_on=1.0)
    assert flat.dip == 0.0 and flat.recovery_time == 0.0


def test_steady_window_rejects_an_empty_window():
    with pytest.raises(ValueError, match="no sample"):
        metrics.steady_window(np.arange(10.0), 20.0)
    assert metrics.steady_window(np.arange(10.0), 2.0, 5.0).sum() == 3
