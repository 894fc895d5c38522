"""The PI speed controller of paper A's comparison (Section V-B): the baseline the EMPSC is measured against.

Design by pole-zero cancellation. With the current loop taken as ideal (its 1000 Hz bandwidth is
eight times the speed loop's), the speed plant of (2) is

    G(s) = ω(s) / i_q(s) = K_t / (J s + F),

a single pole at s = −F/J. The PI C(s) = K_p + K_i/s = K_p (s + K_i/K_p)/s places its zero on that
pole, K_i/K_p = F/J, so the open loop is the integrator L(s) = K_p K_t / (J s), whose gain crosses 1 at
ω_c = K_p K_t / J. For the cut-off ω_c = 2π·125 Hz:

    K_p = ω_c J / K_t,     K_i = ω_c F / K_t.

The cancelled pole stays in the response to a load torque: after a fast transient at ω_c, a load
error decays like exp(−F t / J), J/F ≈ 5.6 s with the drive's F. That slow recovery is the design's,
not a fault of the implementation.

Discretised at T_s with a forward-Euler integrator. Anti-windup by conditional integration: while
the output is clamped to ±i_q_max, the integrator holds whenever the error would push it further into
the limit, so a long saturated acceleration does not leave a wound-up integral to overshoot with.
"""

from __future__ import annotations

import math

from .base import SpeedSample
from .params import PAPER_A, PaperAParameters


class PISpeedController:
    """PI speed loop with anti-windup; implements :class:`services.control.base.SpeedController`.

    Attributes
    ----------
    T_s: speed-loop period (s).
    K_p: proportional gain (A per rad/s).
    K_i: integral gain (A per rad).
    i_q_max: output clamp (A), i_q_ref ∈ [−i_q_max, i_q_max].
    """

    def __init__(self, params: PaperAParameters = PAPER_A, cutoff_hz: float | None = None) -> None:
        omega_c = 2.0 * math.pi * (params.pi_cutoff_hz if cutoff_hz is None else cutoff_hz)
        self.T_s = params.T_s
        self.K_p = omega_c * params.J / params.K_t
        self.K_i = omega_c * params.F / params.K_t
        self.i_q_max = params.i_q_max
        self._integral = 0.0

    def reset(self) -> None:
        """Clear the integrator."""
        self._integral = 0.0

    def update(self, sample: SpeedSample, omega_ref: float) -> float:
        """i_q_ref = K_p e + K_i Σ e T_s, e = ω_ref − ω_m, clamped to ±i_q_max."""
        error = omega_ref - sample.omega_m
        unclamped = self.K_p * error + self._integral
        i_q_ref = min(max(unclamped, -self.i_q_max), self.i_q_max)
        pushing_further = (unclamped > self.i_q_max and error > 0) or (
            unclamped < -self.i_q_max and error < 0
        )
        if not pushing_further:
            self._integral += self.K_i * self.T_s * error
        return i_q_ref
