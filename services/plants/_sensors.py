"""The drive's sensors: incremental encoder, FOAW speed estimator, phase-current sensors.

What the drive samples every current-loop period (encoder count and angle, measured currents) is
compiled by numba, for the drive's compiled current-loop steps (services.plants._drive); the classes'
methods run the same functions. So is FOAW's window search, up to n_max steps once per speed period.
"""

from __future__ import annotations

import math

import numba
import numpy as np

TWO_PI = 2.0 * math.pi


@numba.njit(cache=True)
def encoder_count(per_rad: float, theta_m: float) -> int:
    """Accumulated count at the true mechanical angle θ_m (rad), ``per_rad`` counts per radian."""
    return math.floor(theta_m * per_rad)


@numba.njit(cache=True)
def encoder_theta_e(p: int, counts_per_rev: int, quantum: float, count: int) -> float:
    """Electrical angle θ_e = p θ_m (rad) of a count, wrapped to [0, 2π)."""
    return (p * count % counts_per_rev) * quantum


@numba.njit(cache=True)
def measure_currents(
    g_a: float, offset_a: float, g_b: float, offset_b: float, i_a: float, i_b: float, n_a: float, n_b: float
) -> tuple[float, float]:
    """Measured (i_a, i_b) (A): gains g_x = 1 + gain error, offsets (A), noise samples n_a, n_b (A)."""
    return g_a * i_a + offset_a + n_a, g_b * i_b + offset_b + n_b


class Encoder:
    """Incremental encoder: the mechanical angle floor-quantised to counts_per_rev counts per revolution.

    Parameters
    ----------
    counts_per_rev: counts per mechanical revolution (20000 in paper A, Section V).
    p: pole pairs, to report the electrical angle θ_e = p θ_m.
    """

    def __init__(self, counts_per_rev: int, p: int) -> None:
        self.counts_per_rev = counts_per_rev
        self.p = p
        self.quantum = TWO_PI / counts_per_rev
        self._per_rad = counts_per_rev / TWO_PI

    def count(self, theta_m: float) -> int:
        """Accumulated count (unbounded, signed) at the true mechanical angle θ_m (rad)."""
        return encoder_count(self._per_rad, theta_m)

    def theta_m(self, count: int) -> float:
        """Mechanical angle (rad) of a count."""
        return count * self.quantum

    def theta_e(self, count: int) -> float:
        """Electrical angle θ_e = p θ_m (rad) of a count, wrapped to [0, 2π)."""
        return encoder_theta_e(self.p, self.counts_per_rev, self.quantum, count)


@numba.njit(cache=True)
def foaw_update(hist: np.ndarray, y: float, d: float, T: float) -> tuple[int, float]:
    """:meth:`FOAW.update` on the positions ``hist`` (newest first, shifted in place): (n, estimate)."""
    for i in range(hist.size - 1, 0, -1):
        hist[i] = hist[i - 1]
    hist[0] = y
    # The band test of window n is a bound on its slope s_n = (y − y_n)/n per sample:
    # (y − y_j − d)/j ≤ s_n ≤ (y − y_j + d)/j for every j < n. Carrying the tightest bounds as n
    # grows makes the search O(n_max) instead of O(n_max²).
    lower = -math.inf
    upper = math.inf
    n_ok = 1
    for n in range(2, hist.size):
        j = n - 1
        rise = y - hist[j]
        bound = (rise - d) / j
        if bound > lower:
            lower = bound
        bound = (rise + d) / j
        if bound < upper:
            upper = bound
        slope = (y - hist[n]) / n
        if slope < lower or slope > upper:
            break
        n_ok = n
    return n_ok, (y - hist[n_ok]) / (n_ok * T)


class FOAW:
    """First-order adaptive windowing velocity estimator (end-fit FOAW, Janabi-Sharifi et al. 2000).

    At each sample k the window n grows from 1 while the straight line through the newest position
    y_k and the oldest one y_{k−n} stays within ±d of every sample in between:

        |y_{k−j} − (y_k − b_n j T)| ≤ d   for j = 1 … n−1,   b_n = (y_k − y_{k−n}) / (n T).

    The estimate is the slope b_n of the longest such window (n ≤ n_max). Slow, steady motion gets a
    long window and so a fine resolution (quantum / (n T)); fast changes shrink the window and keep
    the delay short, which a fixed-window difference cannot do.

    Parameters
    ----------
    T: sample period (s).
    n_max: longest window (samples).
    d: noise bound on the positions (their units, rad here).
    """

    def __init__(self, T: float, n_max: int, d: float) -> None:
        if n_max < 1:
            raise ValueError(f"the FOAW window must hold at least one step, got n_max = {n_max}")
        self.T = T
        self.n_max = n_max
        self.d = d
        self._y = np.empty(0)  # positions y_k, y_{k−1}, …, y_{k−n_max}
        self._n = 1

    def reset(self, y0: float) -> None:
        """Start from rest at position y0: the history is y0 over the whole window."""
        self._y = np.full(self.n_max + 1, float(y0))
        self._n = 1

    @property
    def window(self) -> int:
        """Window length n chosen at the last update (samples)."""
        return self._n

    def update(self, y: float) -> float:
        """Take the newest position y and return the velocity estimate (units of y per second)."""
        self._n, estimate = foaw_update(self._y, y, self.d, self.T)
        return estimate


class CurrentSensors:
    """Two phase-current sensors (a and b) with offset and gain error; phase c is inferred.

    Measured i_x = (1 + gain_x) i_x + offset_x + noise, x ∈ {a, b}; i_c = −i_a − i_b, as a drive with
    two sensors computes it. The current loop then regulates the measured currents, so the true ones
    carry a DC part (offsets) or an imbalance (gains).
    """

    def __init__(self, offset_a: float, offset_b: float, gain_a: float, gain_b: float) -> None:
        self.offset_a = offset_a
        self.offset_b = offset_b
        self.g_a = 1.0 + gain_a
        self.g_b = 1.0 + gain_b

    def measure(self, i_a: float, i_b: float, n_a: float, n_b: float) -> tuple[float, float]:
        """Measured (i_a, i_b) (A) from the true ones and the noise samples n_a, n_b (A)."""
        return measure_currents(self.g_a, self.offset_a, self.g_b, self.offset_b, i_a, i_b, n_a, n_b)
