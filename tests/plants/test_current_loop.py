"""SV-PWM limit, current-loop tuning, steady-state torque, anti-windup (locked rotor: J → ∞)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.plants import (
    TABLE_2_F,
    CurrentLoop,
    DriveConfig,
    PMSMDrive,
    PMSMParams,
    RippleConfig,
    svpwm_limit,
)

LOCKED = PMSMParams(J=1e3)
QUIET = DriveConfig(current_noise_std=0.0)
U_MAX = 24.0 / math.sqrt(3.0)


def _locked_drive() -> PMSMDrive:
    return PMSMDrive(params=LOCKED, ripple=RippleConfig.none(), config=QUIET)


def _run(drive: PMSMDrive, i_q_ref: float, periods: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, i_q, tau = [], [], []
    for _ in range(periods):
        _, truth = drive.step(i_q_ref)
        t.extend(truth.t)
        i_q.extend(truth.i_dq[:, 1])
        tau.extend(truth.tau_m)
    return np.array(t), np.array(i_q), np.array(tau)


def test_svpwm_limit_keeps_small_vectors() -> None:
    assert svpwm_limit(3.0, -4.0, 24.0) == (3.0, -4.0)


def test_svpwm_limit_clips_to_the_linear_range_and_keeps_the_direction() -> None:
    u_a, u_b = svpwm_limit(30.0, 40.0, 24.0)
    assert math.hypot(u_a, u_b) == pytest.approx(U_MAX, rel=1e-12)
    assert math.atan2(u_b, u_a) == pytest.approx(math.atan2(40.0, 30.0), rel=1e-12)


def test_current_loop_output_never_exceeds_the_limit() -> None:
    p = PMSMParams()
    loop = CurrentLoop(p.R_s, p.L_d, p.L_q, p.psi_f, p.u_DC, 50e-6, 1000.0)
    for k in range(200):
        u_a, u_b = loop.update(0.0, 50.0, 0.0, 0.0, 0.01 * k, 1500.0)
        assert math.hypot(u_a, u_b) <= U_MAX * (1 + 1e-12)


def test_current_step_has_the_1000_hz_bandwidth() -> None:
    t, i_q, _ = _run(_locked_drive(), 1.0, 4)
    # first-order response at ω_c = 2π·1000 rad/s, behind 1.5 periods of computation and PWM delay
    t63 = t[np.argmax(i_q >= 1.0 - math.exp(-1.0))]
    expected = 1.0 / (2.0 * math.pi * 1000.0) + 1.5 * QUIET.T_c
    assert t63 == pytest.approx(expected, abs=QUIET.T_c)
    assert np.max(i_q) < 1.05
    assert np.all(np.abs(i_q[t >= 1e-3] - 1.0) < 0.01)


def test_steady_state_torque_is_kt_iq_without_ripple() -> None:
    _, i_q, tau = _run(_locked_drive(), 1.5, 40)
    assert i_q[-1] == pytest.approx(1.5, rel=1e-4)
    assert tau[-1] == pytest.approx(LOCKED.K_t * 1.5, rel=1e-4)


def test_anti_windup_holds_the_integrators_inside_the_voltage_range() -> None:
    drive = _locked_drive()
    # 10 A needs R_s·10 A = 14 V > u_DC/√3: the loop saturates for 10 ms
    _, i_q_sat, _ = _run(drive, 10.0, 20)
    assert i_q_sat[-1] < 10.0
    assert abs(drive.current_loop.I_q) <= U_MAX and abs(drive.current_loop.I_d) <= U_MAX
    # back to 1 A: the integral mode (K_i/(K_p + R_s) ≈ 1/ms after the saturation) brings it home
    t, i_q, _ = _run(drive, 1.0, 12)
    assert np.all(np.abs(i_q[t - t[0] >= 5e-3] - 1.0) < 0.05)


def _steady_voltage(params: PMSMParams, omega_m: float, T_L: float) -> float:
    """|u| (V) that holds ω_m against friction and T_L with i_d = 0, from paper A (1), (2), (4)."""
    i_q = (params.F * omega_m + T_L) / params.K_t
    w_e = params.p * omega_m
    return math.hypot(params.R_s * i_q + w_e * params.psi_f, w_e * params.L_q * i_q)


def test_table_2_friction_makes_the_drive_voltage_limited_below_3000_rpm() -> None:
    p = PMSMParams(F=TABLE_2_F)
    rpm = 2.0 * math.pi / 60.0
    assert _steady_voltage(p, 2354.0 * rpm, 0.0) == pytest.approx(U_MAX, rel=1e-3)
    assert _steady_voltage(p, 1919.0 * rpm, 0.1) == pytest.approx(U_MAX, rel=1e-3)
    # and the drive itself stalls there: a 3000 rpm request under full current ends near 2354 rpm
    drive = PMSMDrive(params=p, ripple=RippleConfig.none(), config=QUIET)
    for _ in range(1600):
        _, truth = drive.step(p.i_max)
    assert 2200.0 * rpm < truth.omega_m[-1] < 2354.0 * rpm


def test_corrected_friction_reaches_every_operating_point_of_paper_a() -> None:
    p = PMSMParams()
    rpm = 2.0 * math.pi / 60.0
    assert _steady_voltage(p, 3000.0 * rpm, 0.0) < U_MAX
    assert _steady_voltage(p, 2000.0 * rpm, 0.1) < U_MAX
