"""Encoder quantisation, FOAW on known motions, current-sensor errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.plants import FOAW, CurrentSensors, Encoder

COUNTS = 20000
Q = 2.0 * math.pi / COUNTS
T_S = 0.5e-3


def _quantised(theta_m: float) -> float:
    enc = Encoder(COUNTS, 5)
    return enc.theta_m(enc.count(theta_m))


def test_encoder_floor_quantises_the_mechanical_angle() -> None:
    enc = Encoder(COUNTS, 5)
    assert enc.count(0.0) == 0
    assert enc.count(7.5 * Q) == 7
    assert enc.count(-0.5 * Q) == -1
    assert enc.count(2.0 * math.pi + 0.5 * Q) == COUNTS


def test_encoder_error_is_below_one_count() -> None:
    enc = Encoder(COUNTS, 5)
    theta = np.random.default_rng(3).uniform(-20.0, 20.0, 2000)
    err = np.array([th - enc.theta_m(enc.count(th)) for th in theta])
    assert err.min() >= 0.0 and err.max() < Q


def test_encoder_electrical_angle_is_p_theta_m_wrapped() -> None:
    enc = Encoder(COUNTS, 5)
    for count in (0, 1, 3999, 4000, 4001, 123456, -17):
        theta_e = enc.theta_e(count)
        assert 0.0 <= theta_e < 2.0 * math.pi
        assert math.cos(theta_e) == pytest.approx(math.cos(5 * count * Q), abs=1e-9)
        assert math.sin(theta_e) == pytest.approx(math.sin(5 * count * Q), abs=1e-9)


def test_foaw_is_exact_on_an_unquantised_ramp() -> None:
    foaw = FOAW(T_S, 20, 1e-12)
    foaw.reset(0.0)
    omega = 123.4
    for k in range(1, 40):
        est = foaw.update(omega * k * T_S)
    assert est == pytest.approx(omega, rel=1e-9)
    assert foaw.window == 20


def test_foaw_resolves_a_quantised_ramp_beyond_the_one_step_difference() -> None:
    omega = 37.0  # rad/s, a count every 8.5 µs: 58.9 counts per sample
    foaw = FOAW(T_S, 20, Q)
    foaw.reset(0.0)
    errors = []
    for k in range(1, 400):
        est = foaw.update(_quantised(omega * k * T_S))
        if k > 40:
            errors.append(est - omega)
    # one-step difference resolves only Q/T_s = 0.63 rad/s; the full window Q/(20 T_s)
    assert max(abs(e) for e in errors) <= Q / (20 * T_S) + 1e-12
    assert foaw.window == 20


def _sine_errors(amplitude: float, freq: float) -> tuple[float, float, float, float]:
    """RMS error of FOAW, of the 1-sample and of the 20-sample difference on a quantised sine, and
    FOAW's mean window."""
    w = 2.0 * math.pi * freq
    foaw = FOAW(T_S, 20, Q)
    foaw.reset(0.0)
    ys = [0.0] * 21
    e_foaw, e_1, e_20, windows = [], [], [], []
    for k in range(1, 4000):
        t = k * T_S
        ys.append(_quantised(amplitude * math.sin(w * t)))
        est = foaw.update(ys[-1])
        true = amplitude * w * math.cos(w * t)
        if k > 40:
            e_foaw.append(est - true)
            e_1.append((ys[-1] - ys[-2]) / T_S - true)
            e_20.append((ys[-1] - ys[-21]) / (20 * T_S) - true)
            windows.append(foaw.window)
    rms = [float(np.sqrt(np.mean(np.square(e)))) for e in (e_foaw, e_1, e_20)]
    return rms[0], rms[1], rms[2], float(np.mean(windows))


def test_foaw_beats_both_fixed_windows_on_a_slow_sine() -> None:
    foaw, one, twenty, window = _sine_errors(0.05, 5.0)
    assert foaw < 0.7 * one and foaw < 0.7 * twenty
    assert window > 10


def test_foaw_falls_back_to_short_windows_on_a_fast_sine() -> None:
    foaw, one, twenty, window = _sine_errors(2.0, 10.0)
    assert window < 2
    assert foaw < 1.1 * one and foaw < 0.1 * twenty


def test_foaw_rejects_an_empty_window() -> None:
    with pytest.raises(ValueError):
        FOAW(T_S, 0, Q)


def test_current_sensors_apply_gain_offset_and_noise() -> None:
    sensors = CurrentSensors(offset_a=0.01, offset_b=-0.02, gain_a=0.03, gain_b=-0.01)
    i_a, i_b = sensors.measure(2.0, -1.0, 0.001, 0.0)
    assert i_a == pytest.approx(1.03 * 2.0 + 0.01 + 0.001)
    assert i_b == pytest.approx(0.99 * -1.0 - 0.02)


def _foaw_by_definition(history: list[float], n_max: int, d: float, T: float) -> float:
    """End-fit FOAW written straight from its definition, O(n²): history[0] is the newest sample."""
    y = history[0]
    n_ok = 1
    for n in range(2, n_max + 1):
        slope = (y - history[n]) / n
        if any(abs(history[j] - (y - slope * j)) > d for j in range(1, n)):
            break
        n_ok = n
    return (y - history[n_ok]) / (n_ok * T)


def test_foaw_equals_its_definition_on_random_motion() -> None:
    rng = np.random.default_rng(5)
    n_max = 30
    foaw = FOAW(T_S, n_max, Q)
    foaw.reset(0.0)
    history = [0.0] * (n_max + 1)
    speed = 50.0
    position = 0.0
    for _ in range(3000):
        speed += rng.normal(0.0, 2.0)
        position += speed * T_S
        y = _quantised(position) + Q * 0.3 * rng.standard_normal()
        history = [y, *history[:-1]]
        expected = _foaw_by_definition(history, n_max, Q, T_S)
        assert foaw.update(y) == pytest.approx(expected, rel=1e-9, abs=1e-9)
