"""The extended-state observer: pole placement, convergence to a constant disturbance."""

from __future__ import annotations

import math

import numpy as np
import pytest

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
