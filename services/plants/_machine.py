"""The PMSM in the rotor (d-q) frame with flux harmonics and cogging, and its RK4 integrator.

State x = (i_d, i_q, ω_m, θ_e): d-q currents (A), mechanical speed (rad/s), electrical angle (rad).
Input: the stationary-frame voltage (u_α, u_β) (V), which the averaged inverter holds over one PWM
period, and the load torque T_L (Nm).

Flux model. The PM flux linkage of phase a is ψ_a(θ) = ψ_f (cos θ + Σ_n ψ_n cos nθ), n ∈ {5, 7, 11, 13},
with b and c shifted by ∓2π/3 in θ. The 5th and 11th form negative-sequence sets, the 7th and 13th
positive ones, so the amplitude-invariant Park transform gives

    λ_d(θ) = ψ_f [1 + (ψ_5 + ψ_7) cos 6θ + (ψ_11 + ψ_13) cos 12θ]
    λ_q(θ) = ψ_f [(ψ_7 − ψ_5) sin 6θ + (ψ_13 − ψ_11) sin 12θ].

Voltage equations. With flux linkages L_d i_d + λ_d and L_q i_q + λ_q, the rotor-frame equations are

    L_d di_d/dt = u_d − R_s i_d + ω_e L_q i_q − e_d
    L_q di_q/dt = u_q − R_s i_q − ω_e L_d i_d − e_q,      ω_e = p ω_m,

with the back-EMF e_d = ω_e (λ_d' − λ_q), e_q = ω_e (λ_q' + λ_d), ' = d/dθ. Sinusoidal flux gives e_d = 0,
e_q = ω_e ψ_f, which is paper A (1). Written out, with k_d = e_d/(ω_e ψ_f) and k_q = e_q/(ω_e ψ_f):

    k_d = −(6a_6 + b_6) sin 6θ − (12a_12 + b_12) sin 12θ,
    k_q = 1 + (a_6 + 6b_6) cos 6θ + (a_12 + 12b_12) cos 12θ,

where a_6 = ψ_5 + ψ_7, b_6 = ψ_7 − ψ_5, a_12 = ψ_11 + ψ_13, b_12 = ψ_13 − ψ_11. A 7th harmonic alone
gives k_q = 1 + 7ψ_7 cos 6θ: the n-th flux harmonic is an n·ψ_n back-EMF harmonic, as it must be.

Torque. The air-gap power 1.5 (e_d i_d + e_q i_q) + the reluctance term, divided by ω_m, gives

    T_E = 1.5 p [ψ_f (k_d i_d + k_q i_q) + (L_d − L_q) i_d i_q],

which is paper A (3) for sinusoidal flux and (4) when also L_d = L_q. The generated torque adds the
cogging of paper A (44), τ_m = T_E + T_cog_6 sin 6θ + T_cog_12 sin 12θ, and the mechanics are paper A (2):

    J dω_m/dt = τ_m − F ω_m − T_L,      dθ_e/dt = p ω_m.

Integration. Classical RK4 with a fixed sub-step h; the input is constant over a step. Its global error
is O(h⁴) (tests/plants/test_integrator.py measures the order). At the default h = 25 µs, against
solve_ivp (DOP853, rtol = 1e-10, atol = 1e-12) over 20 ms at 3000 rpm with every flux and cogging
harmonic on, the global error is 5e-6 A on the currents and 3e-6 rad/s on the speed.

The model's functions are compiled by numba (cached beside this module), over a vector of constants:
they run eight times per current-loop step, 80 times per speed period, and as Python bytecode they
were half the cost of a drive step. The arithmetic is the same operation for operation, so the results
are those of the bytecode (``NUMBA_DISABLE_JIT=1`` runs that).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._params import PMSMParams, RippleConfig

#: A state (i_d, i_q, ω_m, θ_e) as plain floats; the integrator avoids numpy for a four-state system.
State = tuple[float, float, float, float]

# Indices into the constant vector of :func:`constants`.
_P, _R, _L_D, _L_Q, _INV_L_D, _INV_L_Q, _INV_J, _F, _PSI_F = range(9)
_KD_6, _KD_12, _KQ_6, _KQ_12, _T_COG_6, _T_COG_12, _K_T, _K_REL = range(9, 17)


class PMSMModel:
    """Continuous-time PMSM of paper A (1)–(4) with flux harmonics and cogging, see the module docstring.

    Parameters
    ----------
    params: machine parameters (Table 2).
    ripple: amplitudes of the flux harmonics and the cogging torque (the sensor errors act elsewhere).
    """

    def __init__(self, params: PMSMParams, ripple: RippleConfig) -> None:
        self.params = params
        self.ripple = ripple
        #: The constant vector the compiled functions take (:func:`constants`).
        self.constants = constants(params, ripple)
        # The first call in a process loads (or compiles) the machine code, most of a second: here, not
        # in the first period of a drive that runs against the wall clock.
        integrate(self.constants, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1)
        torque(self.constants, 0.0, 0.0, 0.0)

    def derivatives(self, x: State, u_alpha: float, u_beta: float, T_L: float) -> State:
        """dx/dt at state x for the stationary-frame voltage (u_α, u_β) (V) and load torque T_L (Nm)."""
        return derivatives(self.constants, *x, u_alpha, u_beta, T_L)

    def torque(self, i_d: float, i_q: float, theta_e: float) -> float:
        """Generated torque τ_m = T_E + T_cog (Nm) at currents i_d, i_q (A) and electrical angle θ_e (rad)."""
        return torque(self.constants, i_d, i_q, theta_e)

    def back_emf(self, omega_m: float, theta_e: float) -> tuple[float, float]:
        """Rotor-frame back-EMF (e_d, e_q) (V) at speed ω_m (rad/s) and angle θ_e (rad).

        It is the voltage the machine needs at zero current and constant speed, read off the model.
        """
        did, diq, _, _ = derivatives(self.constants, 0.0, 0.0, omega_m, theta_e, 0.0, 0.0, 0.0)
        # with u = 0 and i = 0: L di/dt = −e
        return -self.params.L_d * did, -self.params.L_q * diq

    def integrate(
        self, x: State, u_alpha: float, u_beta: float, T_L: float, h: float, n: int
    ) -> State:
        """Advance x by n RK4 steps of h seconds, with constant voltage (u_α, u_β) and load T_L."""
        return integrate(self.constants, *x, u_alpha, u_beta, T_L, h, n)


def constants(params: PMSMParams, ripple: RippleConfig) -> np.ndarray:
    """The model's constants, in the order of the module's index names: what the compiled functions take."""
    p = float(params.p)
    a_6 = ripple.psi_5 + ripple.psi_7
    b_6 = ripple.psi_7 - ripple.psi_5
    a_12 = ripple.psi_11 + ripple.psi_13
    b_12 = ripple.psi_13 - ripple.psi_11
    values = {
        _P: p,
        _R: params.R_s,
        _L_D: params.L_d,
        _L_Q: params.L_q,
        _INV_L_D: 1.0 / params.L_d,
        _INV_L_Q: 1.0 / params.L_q,
        _INV_J: 1.0 / params.J,
        _F: params.F,
        _PSI_F: params.psi_f,
        _KD_6: 6.0 * a_6 + b_6,
        _KD_12: 12.0 * a_12 + b_12,
        _KQ_6: a_6 + 6.0 * b_6,
        _KQ_12: a_12 + 12.0 * b_12,
        _T_COG_6: ripple.T_cog_6,
        _T_COG_12: ripple.T_cog_12,
        _K_T: 1.5 * p * params.psi_f,
        _K_REL: 1.5 * p * (params.L_d - params.L_q),
    }
    return np.array([values[i] for i in range(len(values))])


@numba.njit(cache=True)
def _shape(c: np.ndarray, th: float) -> tuple[float, float, float, float]:
    """(k_d, k_q, sin 6θ, sin 12θ) at θ_e: the back-EMF shapes per unit of ω_e ψ_f, and the cogging's."""
    s6 = math.sin(6.0 * th)
    c6 = math.cos(6.0 * th)
    s12 = 2.0 * s6 * c6
    c12 = c6 * c6 - s6 * s6
    return -(c[_KD_6] * s6 + c[_KD_12] * s12), 1.0 + c[_KQ_6] * c6 + c[_KQ_12] * c12, s6, s12


@numba.njit(cache=True)
def derivatives(
    c: np.ndarray, i_d: float, i_q: float, w: float, th: float, u_alpha: float, u_beta: float, T_L: float
) -> State:
    """dx/dt, with the constants c of :func:`constants` (see :meth:`PMSMModel.derivatives`)."""
    k_d, k_q, s6, s12 = _shape(c, th)
    cs = math.cos(th)
    sn = math.sin(th)
    w_e = c[_P] * w
    u_d = u_alpha * cs + u_beta * sn
    u_q = u_beta * cs - u_alpha * sn
    did = (u_d - c[_R] * i_d + w_e * (c[_L_Q] * i_q - c[_PSI_F] * k_d)) * c[_INV_L_D]
    diq = (u_q - c[_R] * i_q - w_e * (c[_L_D] * i_d + c[_PSI_F] * k_q)) * c[_INV_L_Q]
    tau = (
        c[_K_T] * (k_d * i_d + k_q * i_q) + c[_K_REL] * i_d * i_q + c[_T_COG_6] * s6 + c[_T_COG_12] * s12
    )
    return did, diq, (tau - c[_F] * w - T_L) * c[_INV_J], w_e


@numba.njit(cache=True)
def torque(c: np.ndarray, i_d: float, i_q: float, th: float) -> float:
    """τ_m with the constants c of :func:`constants` (see :meth:`PMSMModel.torque`)."""
    k_d, k_q, s6, s12 = _shape(c, th)
    return c[_K_T] * (k_d * i_d + k_q * i_q) + c[_K_REL] * i_d * i_q + (c[_T_COG_6] * s6 + c[_T_COG_12] * s12)


@numba.njit(cache=True)
def integrate(
    c: np.ndarray,
    i_d: float,
    i_q: float,
    w: float,
    th: float,
    u_alpha: float,
    u_beta: float,
    T_L: float,
    h: float,
    n: int,
) -> State:
    """n RK4 steps of h with the constants c of :func:`constants` (see :meth:`PMSMModel.integrate`)."""
    h2 = 0.5 * h
    h6 = h / 6.0
    for _ in range(n):
        a1, a2, a3, a4 = derivatives(c, i_d, i_q, w, th, u_alpha, u_beta, T_L)
        b1, b2, b3, b4 = derivatives(
            c, i_d + h2 * a1, i_q + h2 * a2, w + h2 * a3, th + h2 * a4, u_alpha, u_beta, T_L
        )
        c1, c2, c3, c4 = derivatives(
            c, i_d + h2 * b1, i_q + h2 * b2, w + h2 * b3, th + h2 * b4, u_alpha, u_beta, T_L
        )
        d1, d2, d3, d4 = derivatives(
            c, i_d + h * c1, i_q + h * c2, w + h * c3, th + h * c4, u_alpha, u_beta, T_L
        )
        i_d += h6 * (a1 + 2.0 * (b1 + c1) + d1)
        i_q += h6 * (a2 + 2.0 * (b2 + c2) + d2)
        w += h6 * (a3 + 2.0 * (b3 + c3) + d3)
        th += h6 * (a4 + 2.0 * (b4 + c4) + d4)
    return i_d, i_q, w, th
