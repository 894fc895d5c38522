"""PDOB: the bounds (22'), convergence to a known load and known harmonics, the discrete Lyapunov decrease."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.control.params import PAPER_A, RPM_PER_RAD_S
from services.control.pdob import (
    PDOB,
    carried_current,
    carried_current_weight,
    compensation_bounds,
    drive_current_weight,
    regressor,
)
from services.control.pi import PISpeedController
from services.plants import LoadProfile, PMSMDrive, RippleConfig
from tests.conftest import script_output

from .speed_plant import SpeedPlant

#: electrical order -> (k^s, k^c) (Nm): ripple of the order of Table 5's TRF (tens of % of 0.0955 Nm)
RIPPLE = {2: (0.012, -0.006), 6: (0.004, 0.007), 12: (-0.002, 0.003)}
LOAD = 0.08


def _true_rho() -> np.ndarray:
    """ρ = [−T_L, k_2^s, k_2^c, k_6^s, k_6^c, k_12^s, k_12^c] in Nm, as (9)."""
    rho = [-LOAD]
    for n in PAPER_A.harmonics:
        rho += list(RIPPLE[n])
    return np.array(rho)


def _observe_closed_loop(plant: SpeedPlant, rpm: float, n: int, gain_choice=None):
    """Drive the plant with the PI at rpm and run the PDOB beside it, u_c by (19').

    gain_choice(k) picks K_x ∈ [κ1, κ2] at period k (midpoint when None). Yields the observer's
    estimate and the plant after every observe().
    """
    pi, pdob = PISpeedController(), PDOB(current_weight=0.0)
    sample = plant.sample()
    for k in range(n):
        estimate = pdob.observe(sample.omega_m, sample.theta_e, sample.i_q)
        yield k, estimate, pdob
        u = pi.update(sample, rpm / RPM_PER_RAD_S)
        K_x = 0.5 * (PAPER_A.kappa1 + PAPER_A.kappa2) if gain_choice is None else gain_choice(k)
        pdob.apply(K_x * estimate.e_x / PAPER_A.b)
        sample = plant.step(u)


@settings(max_examples=200, deadline=None)
@given(
    e_x=st.floats(-50, 50),
    kappa1=st.floats(0.1, 20),
    spread=st.floats(0.0, 40),
    fraction=st.floats(0.0, 1.0),
)
def test_bounds_are_ordered_and_span_the_lyapunov_gains(e_x, kappa1, spread, fraction):
    kappa2 = kappa1 + spread
    u_c1, u_c2 = compensation_bounds(e_x, PAPER_A.b, kappa1, kappa2)
    assert u_c1 <= u_c2
    u_c = u_c1 + fraction * (u_c2 - u_c1)
    # every u_c in the bounds is (19') for some K_x in [κ1, κ2], so b e_x u_c = K_x e_x² ≥ κ1 e_x²
    assert PAPER_A.b * e_x * u_c >= kappa1 * e_x**2 * (1 - 1e-12) - 1e-300
    assert PAPER_A.b * e_x * u_c <= kappa2 * e_x**2 * (1 + 1e-12) + 1e-300


def test_bounds_follow_the_sign_of_the_error():
    b, k1, k2 = PAPER_A.b, PAPER_A.kappa1, PAPER_A.kappa2
    assert compensation_bounds(2.0, b, k1, k2) == pytest.approx((k1 * 2 / b, k2 * 2 / b))
    assert compensation_bounds(-2.0, b, k1, k2) == pytest.approx((-k2 * 2 / b, -k1 * 2 / b))
    assert compensation_bounds(0.0, b, k1, k2) == (0.0, 0.0)


def test_regressor_layout():
    phi = regressor(0.3, (2, 6))
    assert phi == pytest.approx([1, np.sin(0.6), np.cos(0.6), np.sin(1.8), np.cos(1.8)])


def test_converges_to_load_and_harmonics_on_the_euler_model():
    plant = SpeedPlant(load=LOAD, ripple=RIPPLE, euler=True)
    for k, estimate, _ in _observe_closed_loop(plant, rpm=600, n=6000):
        if k == 5999:
            assert estimate.rho_hat == pytest.approx(_true_rho(), abs=1e-8)
            assert estimate.e_x == pytest.approx(0.0, abs=1e-9)


def test_d_x_is_the_one_step_model_error_under_a_constant_load():
    # φ constant in its load entry: (33) holds exactly, d_x(k) = ε(k) − T_s d(k−1) = T_s φᵀ(ρ̂ − ρ)
    plant = SpeedPlant(load=LOAD, euler=True)
    d_load = -LOAD / PAPER_A.J
    for k, estimate, _ in _observe_closed_loop(plant, rpm=600, n=3000):
        if k > 0:
            assert estimate.d_x == pytest.approx(estimate.epsilon - PAPER_A.T_s * d_load, abs=1e-10)
    assert estimate.d_x == pytest.approx(0.0, abs=1e-9)


def test_converges_on_the_continuous_plant_to_the_period_averaged_disturbance():
    # At 100 rpm the 12th harmonic moves by 0.31 rad per period: forward Euler sees the disturbance
    # averaged over a period, so amplitudes within 1 %, phases within half a period's rotation.
    rpm = 100
    plant = SpeedPlant(load=LOAD, ripple=RIPPLE)
    *_, (_, estimate, _) = _observe_closed_loop(plant, rpm=rpm, n=8000)
    rho, rho_hat = _true_rho(), estimate.rho_hat
    assert rho_hat[0] == pytest.approx(rho[0], rel=1e-3)
    omega_e = rpm / RPM_PER_RAD_S * PAPER_A.p
    for j, n in enumerate(PAPER_A.harmonics):
        true = complex(*rho[1 + 2 * j: 3 + 2 * j])
        est = complex(*rho_hat[1 + 2 * j: 3 + 2 * j])
        assert abs(est) == pytest.approx(abs(true), rel=1e-2)
        shift = abs(np.angle(est / true))
        assert shift <= 0.5 * n * omega_e * PAPER_A.T_s * 1.05 + 1e-3


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_lyapunov_function_decreases_every_period_for_any_gain_in_the_bounds(seed):
    rng = np.random.default_rng(seed)
    plant = SpeedPlant(load=LOAD, ripple=RIPPLE, euler=True)
    rho_J = _true_rho() / PAPER_A.J
    previous = np.inf
    gains = rng.uniform(PAPER_A.kappa1, PAPER_A.kappa2, size=3000)
    for _, estimate, pdob in _observe_closed_loop(plant, rpm=900, n=3000, gain_choice=gains.__getitem__):
        e_rho = rho_J - pdob.rho_hat / PAPER_A.J
        V = 0.5 * e_rho @ e_rho + 0.5 * estimate.e_x**2
        assert V <= previous * (1 + 1e-12) + 1e-18
        previous = V
    assert previous < 1e-6 * (0.5 * rho_J @ rho_J)


def test_observe_and_apply_must_alternate():
    pdob = PDOB()
    with pytest.raises(RuntimeError, match="preceding observe"):
        pdob.apply(0.0)
    pdob.observe(0.0, 0.0, 0.0)
    with pytest.raises(RuntimeError, match="must follow"):
        pdob.observe(0.0, 0.0, 0.0)


def test_carried_current_weight_of_an_ideal_loop_is_zero():
    assert carried_current_weight(PAPER_A.T_s, 0.0, math.inf) == 0.0


@settings(max_examples=50, deadline=None)
@given(delay_fraction=st.floats(0.0, 0.5), bandwidth_hz=st.floats(300.0, 20_000.0),
       i_start=st.floats(-6.5, 6.5), target=st.floats(-6.5, 6.5))
def test_carried_current_is_the_mean_of_a_first_order_response(delay_fraction, bandwidth_hz, i_start, target):
    # the response i(t) of (24')'s derivation, integrated numerically (midpoint rule on a fine grid)
    T_s = PAPER_A.T_s
    delay = delay_fraction * T_s
    tau = 1.0 / (2.0 * math.pi * bandwidth_hz)
    t = (np.arange(200_000) + 0.5) * (T_s / 200_000)
    i = np.where(t < delay, i_start, target + (i_start - target) * np.exp(-(t - delay) / tau))
    i_end = target + (i_start - target) * math.exp(-(T_s - delay) / tau)
    w = carried_current_weight(T_s, delay, bandwidth_hz)
    assert carried_current(i_end, i_start, w) == pytest.approx(float(np.mean(i)), abs=1e-6)


def test_on_the_drive_the_carried_current_beats_the_end_sample_and_the_command():
    # The emulated drive (PI current loop, delay, voltage limit): ī of (24') against the true mean i_q
    # over each period, through a step to 2000 rpm (full current, then the voltage limit) and a load.
    # Ideal current sensors: their offset and gain errors are common to every estimate from samples.
    drive = PMSMDrive(ripple=RippleConfig.none(), seed=0, load=LoadProfile(0.1, 0.25, None))
    pi = PISpeedController()
    drive.reset()
    sample, ref = drive.sample, 2000 / RPM_PER_RAD_S
    weight = drive_current_weight(PAPER_A)
    errors = {"carried": [], "end": [], "command": []}
    for _ in range(800):
        u = pi.update(sample, ref)
        start = sample.i_q
        sample, truth = drive.step(u)
        mean = float(np.mean(truth.i_dq[:, 1]))
        errors["carried"].append(carried_current(sample.i_q, start, weight) - mean)
        errors["end"].append(sample.i_q - mean)
        errors["command"].append(u - mean)
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errors.items()}
    assert rms["carried"] < 0.7 * rms["end"] and rms["carried"] < 0.2 * rms["command"], rms


def test_no_phantom_load_while_the_drive_runs_out_of_voltage():
    # Accelerating to 2000 rpm the current loop saturates: i_q_ref = 6.5 A, i_q ≈ 3.3 A. An observer
    # fed the command would read the missing current as a load of ≈ 0.2 Nm; fed ī it stays near 0.
    drive, pi, pdob = PMSMDrive(seed=0), PISpeedController(), PDOB()
    drive.reset()
    sample, ref = drive.sample, 2000 / RPM_PER_RAD_S
    worst, shortfall = 0.0, 0.0
    for _ in range(500):
        estimate = pdob.observe(sample.omega_m, sample.theta_e, sample.i_q)
        worst = max(worst, abs(estimate.rho_hat[0]))
        u = pi.update(sample, ref)
        pdob.apply(0.0)
        sample, _ = drive.step(u)
        shortfall = max(shortfall, u - sample.i_q)
    assert shortfall > 2.0  # the run does reach the voltage limit
    assert worst < 0.03


def _reference_pdob(params, harmonics, weight, inputs):
    """The discretisation of services.control.pdob's docstring written out in numpy vectors.

    inputs: (x(k), θ_e(k), i_q(k), u_c(k)) per period. Returns (e_x, u_c1, u_c2, ε, d_x, ρ̂) per period.
    """
    T_s, a, b, A, B, J = params.T_s, params.a, params.b, params.A, params.B, params.J
    orders = np.array(harmonics, dtype=float)
    rho_J = np.zeros(1 + 2 * len(harmonics))
    out, previous = [], None
    for x, theta_e, i_q, u_c in inputs:
        pairs = np.column_stack([np.sin(orders * theta_e), np.cos(orders * theta_e)])
        phi = np.concatenate([[1.0], pairs.ravel()])  # φ of (8)-(9)
        if previous is None:
            x_hat, d_x = x, 0.0
        else:
            x_1, i_q_1, phi_1, e_x_1, u_c_1 = previous
            i_bar = (1.0 - weight) * i_q + weight * i_q_1  # (24')
            x_hat = x_hat + T_s * (a * x_1 + b * (i_bar + u_c_1) + phi_1 @ rho_J)  # (11')
            increment = x - A * x_1 - B * i_bar
            rho_J = rho_J + params.K_rho * phi_1 * (increment - T_s * phi_1 @ rho_J) + T_s * phi_1 * e_x_1
            d_x = T_s * phi @ rho_J - increment  # (34)
        e_x = x - x_hat
        bounds = sorted([params.kappa1 * e_x / b, params.kappa2 * e_x / b])  # (22')
        out.append((e_x, *bounds, T_s * phi @ rho_J, d_x, J * rho_J))  # ε of (27)
        previous = (x, i_q, phi, e_x, u_c)
    return out


@settings(max_examples=100, deadline=None)
@given(
    harmonics=st.lists(st.integers(1, 12), max_size=4, unique=True).map(tuple),
    weight=st.floats(0.0, 0.5),
    K_rho=st.floats(1.0, 50.0),
    kappa1=st.floats(1.0, 10.0),
    kappa2=st.floats(10.0, 40.0),
    inputs=st.lists(
        st.tuples(st.floats(-400, 400), st.floats(-100, 100), st.floats(-7, 7), st.floats(-2, 2)),
        min_size=1, max_size=40,
    ),
)
def test_observer_equals_the_reference_equations(harmonics, weight, K_rho, kappa1, kappa2, inputs):
    params = dataclasses.replace(PAPER_A, K_rho=K_rho, kappa1=kappa1, kappa2=kappa2)
    pdob = PDOB(params, harmonics, weight)
    for got_input, want in zip(inputs, _reference_pdob(params, harmonics, weight, inputs), strict=True):
        x, theta_e, i_q, u_c = got_input
        got = pdob.observe(x, theta_e, i_q)
        pdob.apply(u_c)
        scale = 1.0 + abs(x)
        np.testing.assert_allclose([got.e_x, got.u_c1, got.u_c2, got.epsilon, got.d_x], want[:5],
                                   rtol=1e-9, atol=1e-12 * scale)
        np.testing.assert_allclose(got.rho_hat, want[5], rtol=1e-9, atol=1e-15 * scale)
        np.testing.assert_array_equal(pdob.rho_hat, got.rho_hat)


#: A PDOB over 400 periods of random inputs (every slot of the estimate and ρ̂ as bit patterns), with
#: the harmonics of paper A and with none.
_BITS_SCRIPT = """
import numpy as np
from services.control.pdob import PDOB
inputs = np.random.default_rng(2).uniform(-1.0, 1.0, (400, 4)) * [400.0, 100.0, 7.0, 2.0]
for harmonics in ((2, 6, 12), ()):
    pdob = PDOB(harmonics=harmonics)
    for x, theta_e, i_q, u_c in inputs.tolist():
        estimate = pdob.observe(x, theta_e, i_q)
        pdob.apply(u_c)
        print(*(float(v).hex() for v in estimate[:5]), estimate.rho_hat.tobytes().hex())
"""


def test_compiled_observer_computes_what_its_python_source_does() -> None:
    # numba changes the speed of the update (pdob._observe), not one bit of it: with the JIT off,
    # the same source runs on numpy's scalars and BLAS dot products, as the vector form did
    compiled = script_output(_BITS_SCRIPT, disable_jit=False)
    assert compiled == script_output(_BITS_SCRIPT, disable_jit=True) and len(compiled.splitlines()) == 800
