"""A critical region of an mp-QP: where one optimal active set holds, and the affine laws on it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CriticalRegion:
    """One full-dimensional critical region  {θ : A_r θ ≤ b_r}  in the *original* θ units.

    Attributes
    ----------
    A_r, b_r:
        Irredundant inequalities of the region (parameter-set rows included where they are facets).
    active_set:
        Indices of the rows of A z ≤ b + Bθ that hold with equality (a linearly independent set).
    K, k:
        The optimiser z*(θ) = K θ + k, shape (nz, nθ) and (nz,).
    L, l:
        The multipliers of the active rows λ_A(θ) = L θ + l; the others are zero.
    Q_v, q_v, c_v:
        The value function J*(θ) = ½ θᵀ Q_v θ + q_vᵀ θ + c_v.
    center, radius:
        The Chebyshev centre and radius of the region (θ units, radius in scaled units).
    """

    A_r: np.ndarray
    b_r: np.ndarray
    active_set: tuple[int, ...]
    K: np.ndarray
    k: np.ndarray
    L: np.ndarray
    l: np.ndarray
    Q_v: np.ndarray
    q_v: np.ndarray
    c_v: float
    center: np.ndarray
    radius: float

    def contains(self, theta: np.ndarray, tol: float) -> bool:
        """True when A_r θ ≤ b_r + tol."""
        return bool(np.all(self.A_r @ theta <= self.b_r + tol))

    def optimiser(self, theta: np.ndarray) -> np.ndarray:
        """z*(θ) = K θ + k."""
        return self.K @ theta + self.k
