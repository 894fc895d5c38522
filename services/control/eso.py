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

    ẑ(k|k) = ẑ(k|k−1) + M (x(k) − ẑ₁(k|k−1)),     ẑ(k+1|k) = Φ ẑ(k|k) + Γ ī(k),

so the prediction error obeys e(k+1) = Φ(I − M C) e(k) = (Φ − L C) e(k) with L = Φ M. Both eigenvalues
of Φ − LC are placed at p = exp(−ω_o T_s) (the bandwidth parametrisation of an ESO, in discrete time):
trace 2p and determinant p² give

    l₁ = A + 1 − 2p,     l₂ = (1 − p)² / T_s,     M = Φ⁻¹ L = [(l₁ − T_s l₂)/A, l₂].

Like the PDOB (:mod:`.pdob`, (24')), the input is the current carried over the period, ī(k), estimated
from the measured i_q at its two ends, not the commanded i_q_ref: a current loop that lags or saturates
would otherwise be read as a disturbance. The prediction ẑ(k+1|k) is therefore formed at k+1.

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
from .pdob import carried_current, drive_current_weight


class ExtendedStateObserver:
    """Discrete linear ESO of [x, d]; :meth:`update` with x(k) and the measured i_q(k) every period.

    ``current_weight`` is w of (24') (default: the drive's current loop in ``params``).

    The update runs every speed period, where numpy's per-call overhead on 2-vectors outweighs the
    arithmetic: ẑ is kept as two floats [x̂, d̂], Γ and M as the floats of their entries, and only Φ ẑ
    is numpy's product, since its BLAS sums with a fused multiply-add that Python floats cannot
    reproduce (the results stay bit for bit those of the matrix form; see :class:`.pdob.PDOB` for
    why that matters in closed loop). The d entry of the prediction is d̂ itself (ḋ = 0).
    """

    def __init__(
        self,
        params: PaperAParameters = PAPER_A,
        bandwidth_hz: float = ESO_BANDWIDTH_HZ,
        current_weight: float | None = None,
    ) -> None:
        self.params = params
        self.bandwidth_hz = bandwidth_hz
        T_s, A = params.T_s, params.A
        self.pole = math.exp(-2.0 * math.pi * bandwidth_hz * T_s)
        l1 = A + 1.0 - 2.0 * self.pole
        l2 = (1.0 - self.pole) ** 2 / T_s
        self._m1, self._m2 = (l1 - T_s * l2) / A, l2  # M = Φ⁻¹ L
        self._Phi = np.array([[A, T_s], [0.0, 1.0]])
        self._B = params.B  # Γ = [B, 0]
        self.current_weight = (
            drive_current_weight(params) if current_weight is None else float(current_weight)
        )
        self.reset()

    def reset(self) -> None:
        """No estimate: the first :meth:`update` starts at the measured speed with d̂ = 0."""
        self._started = False
        self._x = self._d = 0.0  # ẑ(k|k) = [x̂, d̂]
        self._i_q: float = 0.0

    @property
    def d_hat(self) -> float:
        """Current estimate d̂(k|k) of the lumped disturbance (rad/s²)."""
        return self._d

    def update(self, x: float, i_q: float) -> float:
        """Predict ẑ(k|k−1) with ī(k−1), correct with the measured speed x(k); return d̂(k|k) (rad/s²)."""
        if self._started:
            carried = carried_current(i_q, self._i_q, self.current_weight)
            # first entry of ẑ(k|k−1) = Φ ẑ(k−1|k−1) + Γ ī(k−1)
            x_predicted = float(self._Phi.dot((self._x, self._d))[0]) + self._B * carried
            innovation = x - x_predicted
            self._x = x_predicted + self._m1 * innovation
            self._d = self._d + self._m2 * innovation
        else:
            self._started = True
            self._x, self._d = x, 0.0
        self._i_q = i_q
        return self._d
