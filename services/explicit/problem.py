"""The multi-parametric quadratic program and its validation.

    minimise_z   ½ zᵀ H z + (f + F θ)ᵀ z
    subject to   A z ≤ b + B θ,
                 theta_min ≤ θ ≤ theta_max,   A_theta θ ≤ b_theta,

with H symmetric positive definite, z ∈ R^nz, θ ∈ R^nθ and m inequality rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._settings import PD_TOL
from .errors import InvalidProblemError


def _matrix(name: str, value: object, rows: int | None, cols: int | None) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidProblemError(f"{name} must be a numeric matrix: {exc}") from None
    if array.ndim == 1 and cols == 1:
        array = array.reshape(-1, 1)
    if array.ndim == 0 and rows == 1 and cols == 1:
        array = array.reshape(1, 1)
    if array.ndim != 2:
        raise InvalidProblemError(f"{name} must be 2-D, got shape {array.shape}")
    if (rows is not None and array.shape[0] != rows) or (cols is not None and array.shape[1] != cols):
        raise InvalidProblemError(
            f"{name} must have shape ({rows if rows is not None else '·'}, "
            f"{cols if cols is not None else '·'}), got {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise InvalidProblemError(f"{name} has non-finite entries")
    return array


def _vector(name: str, value: object, length: int) -> np.ndarray:
    try:
        array = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidProblemError(f"{name} must be a numeric vector: {exc}") from None
    if array.shape != (length,):
        raise InvalidProblemError(f"{name} must have length {length}, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise InvalidProblemError(f"{name} has non-finite entries")
    return array


@dataclass(frozen=True)
class MPQP:
    """An mp-QP in the form of the module docstring; validated on construction.

    Raises
    ------
    InvalidProblemError
        On mismatched shapes, non-finite data, an empty or inverted parameter box,
        or an H that is not symmetric positive definite.
    """

    H: np.ndarray
    f: np.ndarray
    F: np.ndarray
    A: np.ndarray
    b: np.ndarray
    B: np.ndarray
    theta_min: np.ndarray
    theta_max: np.ndarray
    A_theta: np.ndarray | None = None
    b_theta: np.ndarray | None = None
    nz: int = field(init=False)
    ntheta: int = field(init=False)
    m: int = field(init=False)

    def __post_init__(self) -> None:
        H = _matrix("H", self.H, None, None)
        nz = H.shape[0]
        if H.shape != (nz, nz) or nz == 0:
            raise InvalidProblemError(f"H must be square and non-empty, got shape {H.shape}")
        theta_min = np.array(self.theta_min, dtype=float).reshape(-1)
        ntheta = theta_min.size
        if ntheta == 0:
            raise InvalidProblemError("theta_min is empty: the problem needs at least one parameter")
        theta_min = _vector("theta_min", theta_min, ntheta)
        theta_max = _vector("theta_max", self.theta_max, ntheta)
        if np.any(theta_max <= theta_min):
            bad = int(np.argmax(theta_max <= theta_min))
            raise InvalidProblemError(
                f"theta_max must exceed theta_min in every entry; entry {bad} has "
                f"[{theta_min[bad]:g}, {theta_max[bad]:g}]"
            )
        f = _vector("f", self.f, nz)
        F = _matrix("F", self.F, nz, ntheta)
        A = _matrix("A", np.zeros((0, nz)) if np.size(self.A) == 0 else self.A, None, nz)
        m = A.shape[0]
        b = _vector("b", self.b, m)
        B = _matrix("B", np.zeros((m, ntheta)) if m == 0 else self.B, m, ntheta)
        if not np.allclose(H, H.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(H).max())):
            raise InvalidProblemError("H must be symmetric")
        H = 0.5 * (H + H.T)
        eig = np.linalg.eigvalsh(H)
        if eig[0] <= PD_TOL * max(abs(eig[-1]), 1.0):
            raise InvalidProblemError(
                f"H must be positive definite; its smallest eigenvalue is {eig[0]:.3g} "
                f"(largest {eig[-1]:.3g})"
            )
        if (self.A_theta is None) != (self.b_theta is None):
            raise InvalidProblemError("A_theta and b_theta must be given together")
        if self.A_theta is not None:
            A_theta = _matrix("A_theta", self.A_theta, None, ntheta)
            b_theta = _vector("b_theta", self.b_theta, A_theta.shape[0])
        else:
            A_theta, b_theta = np.zeros((0, ntheta)), np.zeros(0)
        for name, value in (
            ("H", H), ("f", f), ("F", F), ("A", A), ("b", b), ("B", B),
            ("theta_min", theta_min), ("theta_max", theta_max),
            ("A_theta", A_theta), ("b_theta", b_theta),
        ):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "nz", nz)
        object.__setattr__(self, "ntheta", ntheta)
        object.__setattr__(self, "m", m)

    def scaled(self) -> tuple[MPQP, np.ndarray, np.ndarray]:
        """The same problem in the scaled parameter s ∈ [-1, 1]^nθ, θ = c + D s.

        Returns the scaled problem, the centre c and the diagonal D (as a vector).
        """
        c = 0.5 * (self.theta_max + self.theta_min)
        d = 0.5 * (self.theta_max - self.theta_min)
        problem = MPQP(
            H=self.H,
            f=self.f + self.F @ c,
            F=self.F * d,
            A=self.A,
            b=self.b + self.B @ c,
            B=self.B * d,
            theta_min=-np.ones(self.ntheta),
            theta_max=np.ones(self.ntheta),
            A_theta=self.A_theta * d if self.A_theta.shape[0] else None,
            b_theta=self.b_theta - self.A_theta @ c if self.A_theta.shape[0] else None,
        )
        return problem, c, d

    def objective(self, z: np.ndarray, theta: np.ndarray) -> float:
        """½ zᵀ H z + (f + F θ)ᵀ z."""
        return float(0.5 * z @ self.H @ z + (self.f + self.F @ theta) @ z)

    def parameter_constraints(self) -> tuple[np.ndarray, np.ndarray]:
        """The parameter set as one inequality system  P θ ≤ p  (box rows first, then A_theta)."""
        eye = np.eye(self.ntheta)
        P = np.vstack([eye, -eye, self.A_theta])
        p = np.concatenate([self.theta_max, -self.theta_min, self.b_theta])
        return P, p
