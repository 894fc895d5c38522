"""RK4 of the PMSM model against solve_ivp at tight tolerance: error bound and convergence order."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from services.plants import DriveConfig, PMSMModel, PMSMParams, RippleConfig

#: Every flux and cogging harmonic on, larger than any calibrated value, so the test is a worst case.
STRONG_RIPPLE = RippleConfig.only(
    T_cog_6=0.004, T_cog_12=0.002, psi_5=0.03, psi_7=0.02, psi_11=0.01, psi_13=0.01
)
T_C = DriveConfig().T_c
N_PERIODS = 400  # 20 ms
OMEGA_0 = 3000.0 * 2.0 * math.pi / 60.0
T_L = 0.05
#: The bound the docstrings of _machine and _params state for the default sub-step.
CURRENT_ERROR_BOUND = 1e-5
SPEED_ERROR_BOUND = 1e-5


def _voltage(k: int) -> tuple[float, float]:
    """A voltage vector turning with the rotor, slightly above the back-EMF, held per period."""
    angle = PMSMParams().p * OMEGA_0 * k * T_C + math.pi / 2 + 0.1
    return 13.5 * math.cos(angle), 13.5 * math.sin(angle)


@pytest.fixture(scope="module")
def model() -> PMSMModel:
    return PMSMModel(PMSMParams(), STRONG_RIPPLE)


@pytest.fixture(scope="module")
def reference(model: PMSMModel) -> np.ndarray:
    x = np.array([0.0, 0.0, OMEGA_0, 0.0])
    out = [x]
    for k in range(N_PERIODS):
        u_a, u_b = _voltage(k)
        sol = solve_ivp(
            lambda _t, y, u_a=u_a, u_b=u_b: model.derivatives(tuple(y), u_a, u_b, T_L),
            (0.0, T_C),
            x,
            method="DOP853",
            rtol=1e-10,
            atol=1e-12,
        )
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def _rk4_error(model: PMSMModel, reference: np.ndarray, n_sub: int) -> np.ndarray:
    x = (0.0, 0.0, OMEGA_0, 0.0)
    out = [x]
    for k in range(N_PERIODS):
        u_a, u_b = _voltage(k)
        x = model.integrate(x, u_a, u_b, T_L, T_C / n_sub, n_sub)
        out.append(x)
    return np.max(np.abs(np.array(out) - reference), axis=0)


def test_reference_is_a_real_operating_point(reference: np.ndarray) -> None:
    # the test only means something if currents flow and the rotor turns fast
    assert np.ptp(reference[:, 1]) > 0.5
    assert reference[-1, 2] > 0.9 * OMEGA_0


def test_default_substep_meets_the_stated_error(model: PMSMModel, reference: np.ndarray) -> None:
    err = _rk4_error(model, reference, DriveConfig().n_sub)
    assert max(err[0], err[1]) < CURRENT_ERROR_BOUND
    assert err[2] < SPEED_ERROR_BOUND


def test_convergence_order_is_four(model: PMSMModel, reference: np.ndarray) -> None:
    e4 = _rk4_error(model, reference, 4)
    e8 = _rk4_error(model, reference, 8)
    order = np.log2(e4[:3] / e8[:3])
    assert np.all((order > 3.6) & (order < 4.4)), order
