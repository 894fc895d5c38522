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
"""

from __future__ import annotations

import math
from collections.abc import Callable

from ._params import PMSMParams, RippleConfig

#: A state (i_d, i_q, ω_m, θ_e) as plain floats; the integrator avoids numpy for a four-state system.
State = tuple[float, float, float, float]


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
        self._derivatives, self._torque, self._integrate = _build(params, ripple)

    def derivatives(self, x: State, u_alpha: float, u_beta: float, T_L: float) -> State:
        """dx/dt at state x for the stationary-frame voltage (u_α, u_β) (V) and load torque T_L (Nm)."""
        return self._derivatives(*x, u_alpha, u_beta, T_L)

    def torque(self, i_d: float, i_q: float, theta_e: float) -> float:
        """Generated torque τ_m = T_E + T_cog (Nm) at currents i_d, i_q (A) and electrical angle θ_e (rad)."""
        return self._torque(i_d, i_q, theta_e)

    def back_emf(self, omega_m: float, theta_e: float) -> tuple[float, float]:
        """Rotor-frame back-EMF (e_d, e_q) (V) at speed ω_m (rad/s) and angle θ_e (rad).

        It is the voltage the machine needs at zero current and constant speed, read off the model.
        """
        did, diq, _, _ = self._derivatives(0.0, 0.0, omega_m, theta_e, 0.0, 0.0, 0.0)
        # with u = 0 and i = 0: L di/dt = −e
        return -self.params.L_d * did, -self.params.L_q * diq

    def integrate(
        self, x: State, u_alpha: float, u_beta: float, T_L: float, h: float, n: int
    ) -> State:
        """Advance x by n RK4 steps of h seconds, with constant voltage (u_α, u_β) and load T_L."""
        return self._integrate(x, u_alpha, u_beta, T_L, h, n)


def _build(
    params: PMSMParams, ripple: RippleConfig
) -> tuple[Callable[..., State], Callable[[float, float, float], float], Callable[..., State]]:
    """(derivatives, torque, integrate) as closures over plain-float constants: per call they cost far
    less than numpy on four states, and the drive calls them without a method frame in between."""
    p = float(params.p)
    R = params.R_s
    L_d = params.L_d
    L_q = params.L_q
    inv_L_d = 1.0 / L_d
    inv_L_q = 1.0 / L_q
    inv_J = 1.0 / params.J
    F = params.F
    psi_f = params.psi_f
    a_6 = ripple.psi_5 + ripple.psi_7
    b_6 = ripple.psi_7 - ripple.psi_5
    a_12 = ripple.psi_11 + ripple.psi_13
    b_12 = ripple.psi_13 - ripple.psi_11
    kd_6 = 6.0 * a_6 + b_6
    kd_12 = 12.0 * a_12 + b_12
    kq_6 = a_6 + 6.0 * b_6
    kq_12 = a_12 + 12.0 * b_12
    T_cog_6 = ripple.T_cog_6
    T_cog_12 = ripple.T_cog_12
    k_T = 1.5 * p * psi_f
    k_rel = 1.5 * p * (L_d - L_q)
    sin = math.sin
    cos = math.cos

    def shape(th: float) -> tuple[float, float, float]:
        """(k_d, k_q, T_cog) at θ_e: back-EMF shapes per unit of ω_e ψ_f, and the cogging torque."""
        s6 = sin(6.0 * th)
        c6 = cos(6.0 * th)
        s12 = 2.0 * s6 * c6
        c12 = c6 * c6 - s6 * s6
        return (
            -(kd_6 * s6 + kd_12 * s12),
            1.0 + kq_6 * c6 + kq_12 * c12,
            T_cog_6 * s6 + T_cog_12 * s12,
        )

    def derivatives(
        i_d: float, i_q: float, w: float, th: float, u_alpha: float, u_beta: float, T_L: float
    ) -> State:
        # shape() written out: this runs eight times per current-loop step, and the call costs ~20 %
        s6 = sin(6.0 * th)
        c6 = cos(6.0 * th)
        s12 = 2.0 * s6 * c6
        c12 = c6 * c6 - s6 * s6
        k_d = -(kd_6 * s6 + kd_12 * s12)
        k_q = 1.0 + kq_6 * c6 + kq_12 * c12
        c = cos(th)
        s = sin(th)
        w_e = p * w
        u_d = u_alpha * c + u_beta * s
        u_q = u_beta * c - u_alpha * s
        did = (u_d - R * i_d + w_e * (L_q * i_q - psi_f * k_d)) * inv_L_d
        diq = (u_q - R * i_q - w_e * (L_d * i_d + psi_f * k_q)) * inv_L_q
        tau = k_T * (k_d * i_d + k_q * i_q) + k_rel * i_d * i_q + T_cog_6 * s6 + T_cog_12 * s12
        return did, diq, (tau - F * w - T_L) * inv_J, w_e

    def torque(i_d: float, i_q: float, th: float) -> float:
        k_d, k_q, T_cog = shape(th)
        return k_T * (k_d * i_d + k_q * i_q) + k_rel * i_d * i_q + T_cog

    def integrate(x: State, u_alpha: float, u_beta: float, T_L: float, h: float, n: int) -> State:
        f = derivatives
        i_d, i_q, w, th = x
        h2 = 0.5 * h
        h6 = h / 6.0
        for _ in range(n):
            a1, a2, a3, a4 = f(i_d, i_q, w, th, u_alpha, u_beta, T_L)
            b1, b2, b3, b4 = f(i_d + h2 * a1, i_q + h2 * a2, w + h2 * a3, th + h2 * a4, u_alpha, u_beta, T_L)
            c1, c2, c3, c4 = f(i_d + h2 * b1, i_q + h2 * b2, w + h2 * b3, th + h2 * b4, u_alpha, u_beta, T_L)
            d1, d2, d3, d4 = f(i_d + h * c1, i_q + h * c2, w + h * c3, th + h * c4, u_alpha, u_beta, T_L)
            i_d += h6 * (a1 + 2.0 * (b1 + c1) + d1)
            i_q += h6 * (a2 + 2.0 * (b2 + c2) + d2)
            w += h6 * (a3 + 2.0 * (b3 + c3) + d3)
            th += h6 * (a4 + 2.0 * (b4 + c4) + d4)
        return i_d, i_q, w, th

    return derivatives, torque, integrate
