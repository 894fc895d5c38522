"""PI speed controller: pole-zero cancellation gains, closed-loop pole, integral action, anti-windup."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.control import metrics
from services.control.params import PAPER_A, RPM_PER_RAD_S
from services.control.pi import PISpeedController

from .speed_plant import SpeedPlant, run


def test_gains_cancel_the_mechanical_pole_at_the_cut_off():
    pi = PISpeedController()
    omega_c = 2 * math.pi * 125.0
    assert pi.K_i / pi.K_p == pytest.approx(PAPER_A.F / PAPER_A.J, rel=1e-12)
    # the open loop K_p K_t / (J s) has unit gain at ω_c
    assert pi.K_p * PAPER_A.K_t / (PAPER_A.J * omega_c) == pytest.approx(1.0, rel=1e-12)
    assert pi.T_s == 0.5e-3


def test_small_step_decays_with_the_designed_closed_loop_pole():
    pi = PISpeedController()
    omega, command = run(pi, SpeedPlant(), omega_ref=1.0, n=40)
    assert np.max(np.abs(command)) < PAPER_A.i_q_max  # linear: no clamping
    error = 1.0 - omega
    ratios = error[1:8] / error[:7]
    # cancellation leaves the integrator loop: one real pole at ≈ 1 − ω_c T_s
    assert ratios == pytest.approx(np.full(7, 1 - 2 * math.pi * 125.0 * PAPER_A.T_s), abs=5e-3)


def test_load_error_decays_with_the_cancelled_mechanical_pole():
    # the cancelled pole −F/J is unobservable from the reference but not from a load: after the fast
    # transient the speed error under a constant load decays like exp(−F t / J)
    pi = PISpeedController()
    ref = 1000 / RPM_PER_RAD_S
    omega, _ = run(pi, SpeedPlant(load=0.1), omega_ref=ref, n=8000)
    t1, t2 = 1.0, 3.0
    error = ref - omega
    ratio = error[int(t2 / PAPER_A.T_s)] / error[int(t1 / PAPER_A.T_s)]
    assert ratio == pytest.approx(np.exp(-PAPER_A.F / PAPER_A.J * (t2 - t1)), rel=1e-2)


def test_saturated_step_is_clamped_and_anti_windup_prevents_overshoot():
    pi = PISpeedController()
    ref = 2000 / RPM_PER_RAD_S
    omega, command = run(pi, SpeedPlant(), omega_ref=ref, n=2000)
    assert np.max(np.abs(command)) == pytest.approx(PAPER_A.i_q_max)
    t = np.arange(1, 2001) * PAPER_A.T_s
    # without anti-windup the integral of a 0.2 s saturated ramp (≈ 140 A) would overshoot by hundreds of rpm
    assert metrics.overshoot(t, omega, ref) < 1.0
    assert metrics.settling_time(t, omega, ref) < 0.25


def test_reset_clears_the_integrator():
    pi = PISpeedController()
    run(pi, SpeedPlant(load=0.2), omega_ref=100.0, n=500)
    pi.reset()
    fresh = PISpeedController()
    sample = SpeedPlant(omega=50.0).sample()
    assert pi.update(sample, 60.0) == fresh.update(sample, 60.0)
