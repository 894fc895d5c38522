r"""A linear extended-state observer (ESO) of the lumped disturbance, for the MPC-ESO baseline.

Model
-----
The speed model (6), ẋ = a x + b u + d, extended by the lumped disturbance as a state held constant,
ḋ = 0, and discretised like the PDOB (forward Euler, A = 1 + aT_s, B = bT_s):

    [x; d](k+1) = Φ [x; d](k) + Γ u(k),   Φ = [[A, T_s], [0, 1]],   Γ = [B, 0],   y = x.

Unlike the PDOB it knows nothing of the disturbance's periodic structure: d is one slowly varying
number, load and ripple together.

Estimator
---------
Current-estimator form: the measurement x(k) corrects the prediction before it is used,

    ẑ(k|k) = ẑ(k|k−1) + M (x(k) − ẑ₁(k|k−1)),     ẑ(k+1|k) = Φ ẑ(k|k) + Γ u(k),

so the prediction error obeys e(k+1) = Φ(I − M C) e(k) = (Φ − L C) e(k) with L = Φ M. Both eigenvalues
of Φ − LC are placed at p = exp(−ω_o T_s) (the bandwidth parametrisation of an ESO, in discrete time):
trace 2p and determinant p² give

    l₁ = A + 1 − 2p,     l₂ = (1 − p)² / T_s,     M = Φ⁻¹ L = [(l₁ − T_s l₂)/A, l₂].

Bandwidth choice
----------------
ESO_BANDWIDTH_HZ (in _settings) = 50 Hz, ω_o = 2π·50 rad/s, p ≈ 0.855 at T_s = 0.5 ms:

- a load step is estimated within ≈ 6/ω_o ≈ 19 ms (the double pole's 2 % time), faster than the
  closed speed loop settles, which is what a disturbance estimate fed forward needs;
- ω_o is 20 times below the speed loop's 1 kHz Nyquist frequency, where forward Euler and the
  held-over-the-period disturbance are still faithful models;
- the correction of d̂ per period is (1 − p)² ≈ 0.021 of the speed error over T_s, so one encoder
  count of speed noise (2π/20000 rad over 0.5 ms, 0.63 rad/s) moves ε = T_s d̂ by only 0.013 rad/s.

The price is that ripple harmonics above about ω_o are not followed: at 2000 rpm the 2nd electrical
harmonic is at 333 Hz. That is the limitation the PDOB's periodic regressor removes.
"""

from __future__ import annotations

import math

import numpy as np

from ._settings import ESO_BANDWIDTH_HZ
from .params import PAPER_A, PaperAParameters


class ExtendedStateObserver:
    """Discrete linear ESO of [x, d]; :meth:`update` with x(k), then :meth:`apply` with u(k)."""

    def __init__(self, params: PaperAParameters = PAPER_A, bandwidth_hz: float = ESO_BANDWIDTH_HZ) -> None:
        self.params = params
        self.bandwidth_hz = bandwidth_hz
        T_s, A = params.T_s, params.A
        self.pole = math.exp(-2.0 * math.pi * bandwidth_hz * T_s)
        l1 = A + 1.0 - 2.0 * self.pole
        l2 = (1.0 - self.pole) ** 2 / T_s
        self.M = np.array([(l1 - T_s * l2) / A, l2])
        self._Phi = np.array([[A, T_s], [0.0, 1.0]])
        self._Gamma = np.array([params.B, 0.0])
        self.reset()

    def reset(self) -> None:
        """No estimate: the first :meth:`update` starts at the measured speed with d̂ = 0."""
        self._predicted: np.ndarray | None = None
        self._corrected: np.ndarray | None = None

    @property
    def d_hat(self) -> float:
        """Current estimate d̂(k|k) of the lumped disturbance (rad/s²)."""
        return 0.0 if self._corrected is None else float(self._corrected[1])

    def update(self, x: float) -> float:
        """Correct with the measured speed x(k); return d̂(k|k) (rad/s²)."""
        if self._predicted is None:
            self._corrected = np.array([x, 0.0])
        else:
            self._corrected = self._predicted + self.M * (x - self._predicted[0])
        return float(self._corrected[1])

    def apply(self, u: float) -> None:
        """Predict ẑ(k+1|k) with the commanded current u(k)."""
        if self._corrected is None:
            raise RuntimeError("ExtendedStateObserver.apply() needs a preceding update()")
        self._predicted = self._Phi @ self._corrected + self._Gamma * u
