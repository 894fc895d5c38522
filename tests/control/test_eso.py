"""The extended-state observer: pole placement, convergence to a constant disturbance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.control.eso import ExtendedStateObserver
from services.control.params import PAPER_A


def _run(eso, d, n, u=1.0):
    """Euler plant (24) with a constant disturbance d (rad/s²) and a constant current u."""
    x, estimates = 50.0, []
    for _ in range(n):
        estimates.append(eso.update(x, u))
        x = PAPER_A.A * x + PAPER_A.B * u + PAPER_A.T_s * d
    return np.array(estimates)


def test_error_decays_with_the_double_pole_at_the_bandwidth():
    eso = ExtendedStateObserver(bandwidth_hz=50.0)
    p = math.exp(-2 * math.pi * 50.0 * PAPER_A.T_s)
    assert eso.pole == pytest.approx(p)
    d = -300.0
    error = d - _run(eso, d, 100)
    # a double pole at p: error(k) = (c0 + c1 k) p^k, so error(k) / p^k is affine in k
    k = np.arange(2, 100)
    scaled = error[2:] / p**k
    line = np.polyval(np.polyfit(k, scaled, 1), k)
    assert np.max(np.abs(scaled - line)) < 1e-6 * np.max(np.abs(scaled))


def test_converges_to_the_disturbance():
    eso = ExtendedStateObserver()
    estimates = _run(eso, d=-295.3, n=2000)
    assert estimates[-1] == pytest.approx(-295.3, rel=1e-9)
    eso.reset()
    assert eso.d_hat == 0.0


def _reference_eso(params, bandwidth_hz, weight, inputs):
    """The estimator of services.control.eso's docstring in matrix form; d̂(k|k) per (x(k), i_q(k))."""
    T_s, A = params.T_s, params.A
    p = math.exp(-2.0 * math.pi * bandwidth_hz * T_s)
    Phi, Gamma, C = np.array([[A, T_s], [0.0, 1.0]]), np.array([params.B, 0.0]), np.array([1.0, 0.0])
    L = np.array([A + 1.0 - 2.0 * p, (1.0 - p) ** 2 / T_s])
    M = np.linalg.solve(Phi, L)
    z, i_q_1, out = None, None, []
    for x, i_q in inputs:
        if z is None:
            z = np.array([x, 0.0])
        else:
            predicted = Phi @ z + Gamma * ((1.0 - weight) * i_q + weight * i_q_1)  # ẑ(k|k−1), ī of (24')
            z = predicted + M * (x - C @ predicted)  # ẑ(k|k)
        i_q_1 = i_q
        out.append(z[1])
    return out


@settings(max_examples=100, deadline=None)
@given(
    bandwidth_hz=st.floats(5.0, 500.0),
    weight=st.floats(0.0, 0.5),
    inputs=st.lists(st.tuples(st.floats(-400, 400), st.floats(-7, 7)), min_size=1, max_size=60),
)
def test_observer_equals_the_reference_equations(bandwidth_hz, weight, inputs):
    eso = ExtendedStateObserver(PAPER_A, bandwidth_hz, weight)
    got = [eso.update(x, i_q) for x, i_q in inputs]
    assert eso.d_hat == got[-1]
    # d̂ is a difference quotient of speeds: its rounding scales with |x| / T_s
    scale = max(abs(x) for x, _ in inputs) / PAPER_A.T_s
    np.testing.assert_allclose(got, _reference_eso(PAPER_A, bandwidth_hz, weight, inputs), rtol=1e-9,
                               atol=1e-12 * (1.0 + scale))
