"""EMPSC mp-QP: its cost is J(k) of (30) computed from the prediction model, its constraints are (36)–(37)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.control.empsc import (
    APPLIED_OUTPUTS,
    SIGMA_NAMES,
    SigmaBox,
    SigmaOutOfRangeError,
    applied_current,
    build_empsc_problem,
    check_sigma,
    prediction_matrices,
)
from services.control.params import PAPER_A

HORIZONS = st.integers(2, 8)


def _direct_cost(N_p, x_prev, u_prev, rho, rho_hat_eps, x_d, u_c, U):
    """J(k) of (30) from first principles, with no matrix of the builder.

    The true plant (24) with a constant disturbance effect T_s fᵀρ = rho gives x(k) from x(k−1), u(k−1)
    and x(k+1) from the applied u(k) = U_0 − u_c (38); the predictions (26) run step by step from x(k)
    with ū = U and ε = rho_hat_eps. Returns J and the σ the controller would form, (34) and (40).
    """
    A, B = PAPER_A.A, PAPER_A.B
    x = A * x_prev + B * u_prev + rho
    x_next_true = A * x + B * (U[0] - u_c) + rho
    predicted, cost = x, 0.0
    for i in range(N_p):
        predicted = A * predicted + B * U[i] + rho_hat_eps
        if i == 0:
            x_next_predicted = predicted
        cost += PAPER_A.q_weight * (x_d - predicted) ** 2 + PAPER_A.r_weight * U[i] ** 2
    cost += (x_next_true - x_next_predicted) ** 2
    d_x = rho_hat_eps - x + A * x_prev + B * u_prev
    return cost, np.array([d_x, x_d, x, rho_hat_eps, 0.0, 0.0])


def _random_operating_point(rng: np.random.Generator) -> tuple[float, float, float, float, float]:
    """x(k−1), u(k−1), the true disturbance effect T_s fᵀρ, the estimate ε and x_d."""
    x_prev, x_d = rng.uniform(-300, 300, size=2)
    rho, eps = rng.uniform(-0.5, 0.5, size=2)
    return x_prev, rng.uniform(-6.5, 6.5), rho, eps, x_d


@settings(max_examples=100, deadline=None)
@given(N_p=HORIZONS, seed=st.integers(0, 2**32 - 1))
def test_cost_equals_the_direct_cost_up_to_a_constant(N_p, seed):
    rng = np.random.default_rng(seed)
    problem = build_empsc_problem(N_p=N_p)
    point = _random_operating_point(rng)
    differences = []
    for _ in range(4):
        u_c = rng.uniform(-2, 2)
        U = rng.uniform(-6.5, 6.5, size=N_p)
        J, sigma = _direct_cost(N_p, *point, u_c, U)
        differences.append(J - problem.objective(np.r_[u_c, U], sigma))
    # J − (½zᵀQ̄z + σᵀh̄ᵀz) is the constant C of (35): independent of z
    scale = max(1.0, abs(differences[0]))
    assert np.ptp(differences) <= 1e-9 * scale


@settings(max_examples=50, deadline=None)
@given(N_p=HORIZONS, seed=st.integers(0, 2**32 - 1))
def test_constant_is_the_one_of_35(N_p, seed):
    rng = np.random.default_rng(seed)
    problem = build_empsc_problem(N_p=N_p)
    J, sigma = _direct_cost(N_p, *_random_operating_point(rng), 0.0, np.zeros(N_p))
    # at z = 0 the objective vanishes and J is C = d_x² + Σ_i (A^i x + Σ_{j<i} A^j ε − x_d)²
    A = PAPER_A.A
    d_x, x_d, x, eps = sigma[:4]
    free = [A**i * x + sum(A**j for j in range(i)) * eps - x_d for i in range(1, N_p + 1)]
    assert J == pytest.approx(d_x**2 + sum(e * e for e in free), rel=1e-10)
    assert problem.objective(np.zeros(N_p + 1), sigma) == 0.0


def test_prediction_matrices_match_the_recursion():
    A, B, N_p = 0.99, 0.1, 5
    H, Phi_u, Phi_eps = prediction_matrices(A, B, N_p)
    rng = np.random.default_rng(1)
    x, eps, U = 3.0, 0.2, rng.normal(size=N_p)
    predicted, X = x, []
    for i in range(N_p):
        predicted = A * predicted + B * U[i] + eps
        X.append(predicted)
    assert H * x + Phi_u @ U + Phi_eps * eps == pytest.approx(np.array(X), rel=1e-12)


@settings(max_examples=100, deadline=None)
@given(N_p=HORIZONS, seed=st.integers(0, 2**32 - 1))
def test_constraints_are_current_limits_and_compensation_bounds(N_p, seed):
    rng = np.random.default_rng(seed)
    problem = build_empsc_problem(N_p=N_p)
    u_c1, u_c2 = np.sort(rng.uniform(-1, 1, size=2))
    sigma = np.array([0.1, 100.0, 90.0, 0.01, u_c1, u_c2])
    z = np.r_[rng.uniform(-1.5, 1.5), rng.uniform(-9, 9, size=N_p)]
    satisfied = bool(np.all(problem.A @ z <= problem.b + problem.B @ sigma))
    applied = z[1:] - z[0]
    expected = bool(np.all(np.abs(applied) <= PAPER_A.i_q_max) and u_c1 <= z[0] <= u_c2)
    assert satisfied == expected


def test_problem_shape_and_box():
    problem = build_empsc_problem()
    assert (problem.nz, problem.ntheta, problem.m) == (9, 6, 18)
    box = SigmaBox.for_drive()
    assert box.omega == pytest.approx(1.2 * 3000 * 2 * np.pi / 60)
    assert box.u_c == PAPER_A.i_q_max
    # the largest load the drive can hold, 6.5 A · K_t, is inside the ε range with margin 2
    assert box.epsilon == pytest.approx(2 * PAPER_A.T_s * PAPER_A.K_t * 6.5 / PAPER_A.J)
    assert len(SIGMA_NAMES) == problem.ntheta and APPLIED_OUTPUTS == (0, 1)
    with pytest.raises(ValueError, match="N_p"):
        build_empsc_problem(N_p=0)


def test_sigma_outside_the_box_is_flagged_by_name():
    problem = build_empsc_problem()
    inside = np.array([0.0, 200.0, 200.0, 0.0, 0.0, 0.1])
    check_sigma(problem, inside)
    outside = inside.copy()
    outside[3] = 10.0
    with pytest.raises(SigmaOutOfRangeError, match="epsilon = 10"):
        check_sigma(problem, outside)


def test_applied_current_is_38():
    assert applied_current(np.array([0.5, 2.0, 9.0])) == pytest.approx(1.5)
