"""Field-oriented current control inside the drive: d-q PI loops, decoupling, SV-PWM limit.

The period's arithmetic is compiled by numba (:func:`pi_update`, :func:`svpwm_limit`), so the drive's
compiled current-loop steps (services.plants._drive) run it without a Python frame; the operations
are those of the Python source, so the results are too (``NUMBA_DISABLE_JIT=1`` runs that).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._params import HYPOT_MARGIN

# Indices into CurrentLoop.gains, the constants pi_update takes.
_K_P_D, _K_P_Q, _K_I_T_D, _K_I_T_Q, _L_D, _L_Q, _PSI_F, _U_DC, _T_C = range(9)


@numba.njit(cache=True)
def svpwm_limit(u_alpha: float, u_beta: float, u_DC: float) -> tuple[float, float]:
    """Clip a voltage vector to the SV-PWM linear range |u| ≤ u_DC/√3 (V), keeping its direction.

    The averaged inverter then delivers the clipped vector exactly over the PWM period.
    """
    u_max = u_DC / math.sqrt(3.0)
    # |u| is Python's math.hypot, which numba's differs from in the last bit for about 0.6 % of the
    # vectors: clearly inside the range, the squared norm decides alone; on or beyond the limit, where
    # the magnitude scales the vector, Python's own hypot gives it
    if u_alpha * u_alpha + u_beta * u_beta <= u_max * u_max * (1.0 - HYPOT_MARGIN):
        return u_alpha, u_beta
    with numba.objmode(mag="float64"):
        mag = math.hypot(u_alpha, u_beta)
    if mag <= u_max:
        return u_alpha, u_beta
    k = u_max / mag
    return k * u_alpha, k * u_beta


@numba.njit(cache=True)
def pi_update(
    g: np.ndarray,
    I_d: float,
    I_q: float,
    i_d_ref: float,
    i_q_ref: float,
    i_d: float,
    i_q: float,
    theta_e: float,
    omega_e: float,
) -> tuple[float, float, float, float]:
    """One period of :meth:`CurrentLoop.update` with its gains g and integrators I_d, I_q.

    Returns (u_α, u_β, I_d, I_q): the voltage to apply over the next period and the new integrators.
    """
    e_d = i_d_ref - i_d
    e_q = i_q_ref - i_q
    u_d = g[_K_P_D] * e_d + I_d - omega_e * g[_L_Q] * i_q
    u_q = g[_K_P_Q] * e_q + I_q + omega_e * (g[_L_D] * i_d + g[_PSI_F])
    theta = theta_e + 1.5 * omega_e * g[_T_C]
    c = math.cos(theta)
    s = math.sin(theta)
    u_alpha = u_d * c - u_q * s
    u_beta = u_d * s + u_q * c
    ua_lim, ub_lim = svpwm_limit(u_alpha, u_beta, g[_U_DC])
    clipped = ua_lim != u_alpha or ub_lim != u_beta
    if not clipped or e_d * u_d < 0.0:
        I_d += g[_K_I_T_D] * e_d
    if not clipped or e_q * u_q < 0.0:
        I_q += g[_K_I_T_Q] * e_q
    return ua_lim, ub_lim, I_d, I_q


class CurrentLoop:
    """d-q PI current controllers of a FOC drive, run every T_c seconds.

    Tuning by pole-zero cancellation at bandwidth ω_c: the zero K_i/K_p = R_s/L cancels the electrical
    pole, leaving the open loop ω_c/s, so K_p = ω_c L and K_i = ω_c R_s. In discrete time the forward-Euler
    integrator puts the zero at z = 1 − K_i T_c/K_p, so K_i T_c = K_p (1 − e^(−R_s T_c/L)) places it on the
    sampled electrical pole e^(−R_s T_c/L) exactly (K_i = ω_c R_s to first order); a near miss would leave
    a slow tail of a few percent in every current step.

    Decoupling: u_d = PI_d − ω̂_e L_q i_q and u_q = PI_q + ω̂_e (L_d i_d + ψ_f), from paper A (1), with the
    measured currents and the estimated electrical speed ω̂_e.

    Computation delay: the voltage computed from the samples at t_k is applied over [t_{k+1}, t_{k+2}].
    Its mid-point lies 1.5 T_c after the sample, so the inverse Park transform uses θ̂_e + 1.5 ω̂_e T_c;
    the caller holds the result for one period.

    Anti-windup by conditional integration: while the SV-PWM limit clips the vector, an axis integrates
    only when its error would shrink that axis' voltage. Back-calculation with a one-period tracking time
    was tried and rejected: after a large step down it moves the integrator against the proportional
    term, and the current then creeps with the 0.8 ms electrical time constant instead of the loop's.

    Parameters
    ----------
    R_s, L_d, L_q, psi_f: machine parameters (Ω, H, H, Wb).
    u_DC: DC-bus voltage (V).
    T_c: period (s).
    bandwidth_hz: closed-loop bandwidth f_c (Hz), ω_c = 2π f_c.
    """

    def __init__(
        self, R_s: float, L_d: float, L_q: float, psi_f: float, u_DC: float, T_c: float, bandwidth_hz: float
    ) -> None:
        w_c = 2.0 * math.pi * bandwidth_hz
        self.K_p_d = w_c * L_d
        self.K_p_q = w_c * L_q
        self.K_i_T_d = self.K_p_d * (1.0 - math.exp(-R_s * T_c / L_d))
        self.K_i_T_q = self.K_p_q * (1.0 - math.exp(-R_s * T_c / L_q))
        self.L_d = L_d
        self.L_q = L_q
        self.psi_f = psi_f
        self.u_DC = u_DC
        self.T_c = T_c
        #: The constants :func:`pi_update` takes, in the order of the module's index names.
        self.gains = np.array(
            [self.K_p_d, self.K_p_q, self.K_i_T_d, self.K_i_T_q, L_d, L_q, psi_f, u_DC, T_c]
        )
        self.reset()

    def reset(self) -> None:
        """Zero both integrators."""
        self.I_d = 0.0
        self.I_q = 0.0

    def update(
        self, i_d_ref: float, i_q_ref: float, i_d: float, i_q: float, theta_e: float, omega_e: float
    ) -> tuple[float, float]:
        """One period: references and measured currents (A), measured angle (rad) and speed (rad/s).

        Returns the stationary-frame voltage (u_α, u_β) (V) to apply over the next period.
        """
        u_alpha, u_beta, self.I_d, self.I_q = pi_update(
            self.gains, self.I_d, self.I_q, i_d_ref, i_q_ref, i_d, i_q, theta_e, omega_e
        )
        return u_alpha, u_beta
