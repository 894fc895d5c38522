"""Known answers of the PMSM model: torque constant, back-EMF, flux-harmonic derivation, cogging."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.plants import PMSMModel, PMSMParams, RippleConfig, _machine

PARAMS = PMSMParams()
FLUX_HARMONICS = RippleConfig.only(psi_5=0.03, psi_7=0.02, psi_11=0.015, psi_13=0.01)
ANGLES = np.linspace(0.0, 2.0 * math.pi, 37)
OMEGA_M = 150.0
SHIFTS = (0.0, -2.0 * math.pi / 3.0, 2.0 * math.pi / 3.0)


def _park(x_abc: tuple[float, float, float], theta: float) -> tuple[float, float]:
    """Amplitude-invariant Park transform, written out independently of the model."""
    d = sum(x * math.cos(theta + s) for x, s in zip(x_abc, SHIFTS, strict=True)) * 2.0 / 3.0
    q = -sum(x * math.sin(theta + s) for x, s in zip(x_abc, SHIFTS, strict=True)) * 2.0 / 3.0
    return d, q


def _phase_back_emf(ripple: RippleConfig, omega_m: float, theta: float) -> tuple[float, float, float]:
    """e_x = dψ_x/dt of ψ_x = ψ_f (cos θ_x + Σ ψ_n cos nθ_x), θ_x = θ + shift, from the definition."""
    w_e = PARAMS.p * omega_m
    harmonics = {5: ripple.psi_5, 7: ripple.psi_7, 11: ripple.psi_11, 13: ripple.psi_13}
    return tuple(
        -PARAMS.psi_f
        * w_e
        * (math.sin(theta + s) + sum(n * a * math.sin(n * (theta + s)) for n, a in harmonics.items()))
        for s in SHIFTS
    )


def test_torque_is_kt_iq_without_ripple() -> None:
    model = PMSMModel(PARAMS, RippleConfig.none())
    for th in ANGLES:
        assert model.torque(0.3, 2.0, th) == pytest.approx(PARAMS.K_t * 2.0, rel=1e-12)


def test_reluctance_torque_follows_paper_a_3() -> None:
    params = PMSMParams(L_d=1.0e-3, L_q=1.4e-3)
    model = PMSMModel(params, RippleConfig.none())
    i_d, i_q = -1.5, 2.0
    expected = 1.5 * params.p * (params.psi_f * i_q - (params.L_q - params.L_d) * i_d * i_q)
    assert model.torque(i_d, i_q, 0.7) == pytest.approx(expected, rel=1e-12)


def test_sinusoidal_back_emf_is_omega_e_psi_f_on_q() -> None:
    model = PMSMModel(PARAMS, RippleConfig.none())
    e_d, e_q = model.back_emf(OMEGA_M, 1.1)
    assert e_d == pytest.approx(0.0, abs=1e-12)
    assert e_q == pytest.approx(PARAMS.p * OMEGA_M * PARAMS.psi_f, rel=1e-12)


def test_flux_harmonics_match_the_park_transform_of_the_phase_emfs() -> None:
    model = PMSMModel(PARAMS, FLUX_HARMONICS)
    for th in ANGLES:
        expected = _park(_phase_back_emf(FLUX_HARMONICS, OMEGA_M, th), th)
        assert model.back_emf(OMEGA_M, th) == pytest.approx(expected, rel=1e-10, abs=1e-12)


def test_torque_equals_air_gap_power_over_speed() -> None:
    model = PMSMModel(PARAMS, FLUX_HARMONICS)
    i_d, i_q = 0.4, 2.5
    for th in ANGLES:
        i_abc = [i_d * math.cos(th + s) - i_q * math.sin(th + s) for s in SHIFTS]
        e_abc = _phase_back_emf(FLUX_HARMONICS, OMEGA_M, th)
        power = sum(e * i for e, i in zip(e_abc, i_abc, strict=True))
        assert model.torque(i_d, i_q, th) == pytest.approx(power / OMEGA_M, rel=1e-10)


def test_flux_harmonics_give_torque_at_orders_6_and_12_only() -> None:
    model = PMSMModel(PARAMS, FLUX_HARMONICS)
    theta = np.linspace(0.0, 2.0 * math.pi, 256, endpoint=False)
    tau = np.array([model.torque(0.0, 2.0, th) for th in theta])
    spectrum = np.abs(np.fft.rfft(tau)) / len(theta) * 2.0
    present = set(np.flatnonzero(spectrum[1:] > 1e-9) + 1)
    assert present == {6, 12}
    # order 6: 1.5 p ψ_f i_q (7ψ_7 − 5ψ_5), the back-EMF harmonics n·ψ_n
    expected_6 = PARAMS.K_t * 2.0 * abs(7 * FLUX_HARMONICS.psi_7 - 5 * FLUX_HARMONICS.psi_5)
    assert spectrum[6] == pytest.approx(expected_6, rel=1e-9)


def test_cogging_torque_at_zero_current() -> None:
    ripple = RippleConfig.only(T_cog_6=0.003, T_cog_12=-0.001)
    model = PMSMModel(PARAMS, ripple)
    for th in ANGLES:
        expected = 0.003 * math.sin(6 * th) - 0.001 * math.sin(12 * th)
        assert model.torque(0.0, 0.0, th) == pytest.approx(expected, abs=1e-15)


def test_mechanics_follow_paper_a_2() -> None:
    model = PMSMModel(PARAMS, RippleConfig.none())
    did, diq, dw, dth = model.derivatives((0.0, 1.0, 100.0, 0.3), 0.0, 0.0, 0.02)
    assert dw == pytest.approx((PARAMS.K_t * 1.0 - PARAMS.F * 100.0 - 0.02) / PARAMS.J, rel=1e-12)
    assert dth == pytest.approx(PARAMS.p * 100.0, rel=1e-15)


def test_compiled_model_computes_what_its_python_source_does() -> None:
    # The module docstring's promise: numba changes the speed, not one bit of the results.
    model = PMSMModel(PARAMS, RippleConfig(T_cog_6=0.004, T_cog_12=0.002, psi_5=0.03, psi_7=0.02))
    c = model.constants
    rng = np.random.default_rng(5)
    for i_d, i_q, w, th, u_a, u_b in rng.uniform(-1.0, 1.0, (50, 6)) * [3.0, 6.0, 400.0, 40.0, 14.0, 14.0]:
        args = (c, i_d, i_q, w, th, u_a, u_b, 0.02)
        assert _machine.derivatives(*args) == _machine.derivatives.py_func(*args)
        assert _machine.torque(c, i_d, i_q, th) == _machine.torque.py_func(c, i_d, i_q, th)
        assert _machine.integrate(*args, 25e-6, 2) == _machine.integrate.py_func(*args, 25e-6, 2)
