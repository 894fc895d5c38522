"""EMPSC, online MPC and MPC-ESO controllers: QP optimality, explicit = online, closed-loop behaviour."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.control import metrics
from services.control.empsc import (
    APPLIED_OUTPUTS,
    SigmaOutOfRangeError,
    applied_current,
    build_empsc_problem,
)
from services.control.mpc import EMPSCController, MPCESOController, OnlineMPCController, OnlineQP
from services.control.params import PAPER_A, RPM_PER_RAD_S

from .speed_plant import IDEAL_LOOP, SpeedPlant

#: KKT check: slack below which a constraint counts as active, and the optimality tolerance
#: (the online QP is polished on its active set, so it is exact to round-off).
ACTIVE_SLACK = 1e-6
KKT_TOL = 1e-9
#: Explicit and online outputs must agree to this (issue 3).
AGREEMENT_TOL = 1e-6
RIPPLE = {2: (0.012, -0.006), 6: (0.004, 0.007), 12: (-0.002, 0.003)}


def _random_sigma(rng: np.random.Generator, problem) -> np.ndarray:
    sigma = rng.uniform(problem.theta_min, problem.theta_max)
    sigma[4:6] = np.sort(sigma[4:6])
    return sigma


def _kkt_solution(problem, sigma, active):
    """The exact minimiser of the QP with the rows `active` as equalities, and their multipliers."""
    n, G = problem.nz, problem.A[active]
    K = np.block([[problem.H, G.T], [G, np.zeros((len(active), len(active)))]])
    rhs = np.r_[-(problem.f + problem.F @ sigma), (problem.b + problem.B @ sigma)[active]]
    solution = np.linalg.lstsq(K, rhs, rcond=None)[0]
    return solution[:n], solution[n:]


@settings(max_examples=150, deadline=None)
@given(N_p=st.integers(2, 8), seed=st.integers(0, 2**32 - 1))
def test_online_qp_meets_the_kkt_conditions(N_p, seed):
    rng = np.random.default_rng(seed)
    problem = build_empsc_problem(N_p=N_p)
    sigma = _random_sigma(rng, problem)
    z = OnlineQP(problem)(sigma)
    assert z is not None
    slack = problem.b + problem.B @ sigma - problem.A @ z
    assert np.all(slack >= -KKT_TOL)
    active = np.flatnonzero(slack <= ACTIVE_SLACK)
    z_exact, multipliers = _kkt_solution(problem, sigma, active)
    assert np.all(multipliers >= -KKT_TOL)
    assert z == pytest.approx(z_exact, abs=KKT_TOL)


@pytest.fixture(scope="module", params=[2, 3])
def explicit(request):
    """(problem, explicit law) for short horizons; N_p = 8 takes minutes and is a benchmark."""
    from services.explicit import solve

    problem = build_empsc_problem(N_p=request.param)
    return problem, solve(problem, outputs=APPLIED_OUTPUTS)


def test_explicit_law_equals_online_qp_at_random_sigma(explicit):
    problem, law = explicit
    online = OnlineQP(problem)
    rng = np.random.default_rng(7)
    for _ in range(500):
        sigma = _random_sigma(rng, problem)
        z_online, z_explicit = online(sigma), law(sigma)
        assert z_explicit is not None
        assert applied_current(z_explicit) == pytest.approx(applied_current(z_online), abs=AGREEMENT_TOL)
        assert z_explicit[0] == pytest.approx(z_online[0], abs=AGREEMENT_TOL)


def test_explicit_and_online_agree_on_every_period_of_a_closed_loop_run(explicit):
    problem, law = explicit
    online = OnlineMPCController(N_p=problem.nz - 1)
    plant = SpeedPlant(ripple=RIPPLE)
    sample, ref = plant.sample(), 1500 / RPM_PER_RAD_S
    for k in range(1500):
        if k == 800:
            plant.load = 0.1
        i_q_ref = online.update(sample, ref)
        z = law(online.last_sigma)
        assert z is not None
        assert applied_current(z) == pytest.approx(i_q_ref, abs=AGREEMENT_TOL)
        sample = plant.step(i_q_ref)


def test_empsc_controller_runs_on_any_law(explicit):
    problem, law = explicit
    from_law = EMPSCController(law, problem)
    online = OnlineMPCController(N_p=problem.nz - 1)
    plant_a, plant_b = SpeedPlant(ripple=RIPPLE), SpeedPlant(ripple=RIPPLE)
    a, b = plant_a.sample(), plant_b.sample()
    for _ in range(600):
        u_a, u_b = from_law.update(a, 100.0), online.update(b, 100.0)
        assert u_a == pytest.approx(u_b, abs=1e-5)
        a, b = plant_a.step(u_a), plant_b.step(u_b)


def _step(controller, plant, rpm, n, load_at=None, load=0.1):
    controller.reset()
    sample, ref = plant.sample(), rpm / RPM_PER_RAD_S
    omega, command, sigmas, zs = np.empty(n), np.empty(n), [], []
    for k in range(n):
        if k == load_at:
            plant.load = load
        command[k] = controller.update(sample, ref)
        sigmas.append(controller.last_sigma)
        zs.append(controller.last_z)
        sample = plant.step(command[k])
        omega[k] = sample.omega_m
    return omega, command, np.array(sigmas), np.array(zs)


def test_empsc_step_has_no_overshoot_and_rejects_a_load_with_the_pdob():
    # 1200 rpm: the orders 2, 6, 12 (200, 600, 1200 Hz) alias onto distinct frequencies at 2 kHz
    # sampling; at 2000 rpm the 12th is at the sampling rate itself, indistinguishable from the load
    controller = OnlineMPCController(IDEAL_LOOP)
    ref = 1200 / RPM_PER_RAD_S
    omega, command, sigmas, zs = _step(controller, SpeedPlant(euler=True), 1200, 3000, load_at=1000)
    t = np.arange(1, 3001) * PAPER_A.T_s
    assert metrics.overshoot(t[:1000], omega[:1000], ref) < 0.01
    assert np.all(np.abs(command) <= PAPER_A.i_q_max)
    # (23) holds on every period: the QP keeps u_c within the Lyapunov bounds
    assert np.all(zs[:, 0] >= sigmas[:, 4] - 1e-9) and np.all(zs[:, 0] <= sigmas[:, 5] + 1e-9)
    # the observer learns the load: ρ̂_1 = −T_L, and the speed returns to the reference
    assert controller.pdob.rho_hat[0] == pytest.approx(-0.1, rel=1e-3)
    assert abs(omega[-1] - ref) < 0.05


def test_mpc_eso_rejects_a_constant_load():
    controller = MPCESOController(IDEAL_LOOP)
    ref = 1000 / RPM_PER_RAD_S
    omega, _, sigmas, zs = _step(controller, SpeedPlant(euler=True), 1000, 2000, load_at=500)
    assert controller.eso.d_hat == pytest.approx(-0.1 / PAPER_A.J, rel=1e-4)
    assert np.all(zs[:, 0] == pytest.approx(0.0, abs=1e-9))  # u_c is pinned at 0
    assert abs(omega[-1] - ref) < 0.05


def test_sigma_outside_the_box_stops_the_controller():
    controller = OnlineMPCController(N_p=2)
    sample = SpeedPlant().sample()
    with pytest.raises(SigmaOutOfRangeError, match="x_d"):
        controller.update(sample, 5000 / RPM_PER_RAD_S)


def test_a_law_without_solution_inside_the_box_is_an_error():
    problem = build_empsc_problem(N_p=2)
    controller = EMPSCController(lambda sigma: None, problem)
    with pytest.raises(SigmaOutOfRangeError, match="no solution"):
        controller.update(SpeedPlant().sample(), 10.0)


def test_explicit_constructor_compiles_the_law_the_online_controller_solves():
    compiled, online = EMPSCController.explicit(N_p=2), OnlineMPCController(N_p=2)
    plant_a, plant_b = SpeedPlant(load=0.05), SpeedPlant(load=0.05)
    a, b = plant_a.sample(), plant_b.sample()
    for _ in range(300):
        u_a, u_b = compiled.update(a, 150.0), online.update(b, 150.0)
        assert u_a == pytest.approx(u_b, abs=1e-5)
        a, b = plant_a.step(u_a), plant_b.step(u_b)


def test_online_qp_polishes_a_bound_piqp_leaves_3e_5_inside():
    # σ from the 1200 rpm Table 5 run: piqp stops with u_c 2.7e-5 above its active lower bound u_c1
    # (the cost is nearly flat along u_c); the polish must still find the exact KKT point.
    problem = build_empsc_problem()
    sigma = np.array([-9.94741332e-04, 1.25663706e02, 1.26082585e02, 1.97941110e-01,
                      1.10027525e-02, 6.60165148e-02])
    z = OnlineQP(problem)(sigma)
    slack = problem.b + problem.B @ sigma - problem.A @ z
    active = np.flatnonzero(slack <= 1e-9)
    assert 2 * problem.nz - 1 in active  # the row −u_c ≤ −u_c1
    z_exact, multipliers = _kkt_solution(problem, sigma, active)
    assert np.all(multipliers >= -KKT_TOL)
    assert z == pytest.approx(z_exact, abs=KKT_TOL)
