"""The same QP solved online at one θ, with piqp: the exploration's fallback and the validation oracle.

:class:`PiqpQP` is empc's only wrapper of piqp; the MPC's online QP (services.control.mpc) is built on it.
"""

from __future__ import annotations

import numba
import numpy as np
import piqp

from ._lp import linprog_with_duals
from ._settings import FEASIBILITY_TOL
from .polytope import kernel_array
from .problem import MPQP

#: piqp tolerances for point solves; tight, because the active set is read off the solution.
PIQP_EPS = 1e-11
#: piqp's iteration limit for point solves.
PIQP_MAX_ITER = 500
#: Largest |wᵀA| of a kept Farkas certificate, relative to Σ w_i max_j |A_ij|.
_CERTIFICATE_TOL = 1e-12


class PiqpQP:
    """The QP of an MPQP at one θ,  min ½ zᵀHz + (f+Fθ)ᵀz  s.t.  A z ≤ b + Bθ,  by piqp's dense interface.

    empc's one wrapper of piqp: the exploration's :class:`PointSolver` and the MPC's online QP
    (services.control.mpc.OnlineQP) differ only in their tolerances and in what they do with the
    result. The workspace is set up at the first call and then only updated with c = f + Fθ and
    h_u = b + Bθ, which keeps the structure of its factorisation.

    eps: piqp's absolute and relative residual tolerances; max_iter: its iteration limit;
    eps_duality_gap: its absolute and relative duality-gap tolerances (None: piqp's defaults).
    """

    def __init__(
        self, problem: MPQP, eps: float, max_iter: int, eps_duality_gap: float | None = None
    ) -> None:
        self.problem = problem
        self._solver = piqp.DenseSolver()
        settings = self._solver.settings
        settings.eps_abs = settings.eps_rel = eps
        if eps_duality_gap is not None:
            settings.eps_duality_gap_abs = settings.eps_duality_gap_rel = eps_duality_gap
        settings.max_iter = max_iter
        self._ready = False

    def solve(self, theta: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray]:
        """(solved, z, c, h_u) at θ: whether piqp reports the QP solved, its z (its last iterate when
        not), and the QP's c = f + Fθ and h_u = b + Bθ."""
        p = self.problem
        c = p.f + p.F @ theta
        h_u = p.b + p.B @ theta
        if self._ready:
            if p.m:
                self._solver.update(c=c, h_u=h_u)
            else:
                self._solver.update(c=c)
        else:
            if p.m:
                self._solver.setup(np.asfortranarray(p.H), c, G=np.asfortranarray(p.A), h_u=h_u)
            else:
                self._solver.setup(np.asfortranarray(p.H), c)
            self._ready = True
        solved = self._solver.solve() == piqp.PIQP_SOLVED
        return solved, np.array(self._solver.result.x), c, h_u


class PointSolver:
    """z*(θ) at one θ, piqp's own solution (:class:`PiqpQP` at PIQP_EPS), with an LP's verdict where
    piqp reports none; the exploration reads the active set off it and checks every region it builds."""

    def __init__(self, problem: MPQP) -> None:
        self.problem = problem
        self._qp = PiqpQP(problem, PIQP_EPS, PIQP_MAX_ITER)
        self.feasible = FeasibilityTest(problem)

    def __call__(self, theta: np.ndarray) -> np.ndarray | None:
        """The optimiser z*(θ), or None when the QP is infeasible at θ."""
        # piqp needs many iterations to give up on an infeasible QP; a known certificate is a proof.
        if self.feasible.certainly_infeasible(theta):
            return None
        solved, z, _, _ = self._qp.solve(theta)
        if solved:
            return z
        # piqp's infeasibility verdicts and its iteration limit both happen near the boundary of the
        # feasible set, and on badly scaled rows (MPQP1 has right-hand sides of 1e7) a false
        # "infeasible" would cut the feasible set short. An LP decides; an unsolved z from a feasible QP
        # is still returned, since the exploration checks every region it builds from it.
        if self.feasible(theta):
            return z
        return None


def is_feasible(p: MPQP, theta: np.ndarray) -> bool:
    """Whether some z satisfies A z ≤ b + Bθ, by the LP  min t  s.t.  A z − t ≤ b + Bθ,  t ≥ −1.

    Each row is first divided by the norm of (A_i, b_i + B_iθ), so the slack t is relative to that row
    alone: MPQP1 mixes rows of order 1 with right-hand sides of 1e7.
    """
    return _feasibility_lp(p, theta)[0]


def _row_scales(p: MPQP, rhs: np.ndarray) -> np.ndarray:
    scale = np.sqrt(np.sum(p.A**2, axis=1) + rhs**2)
    return np.where(scale > 0, scale, 1.0)


def _feasibility_lp(p: MPQP, theta: np.ndarray) -> tuple[bool, np.ndarray | None]:
    """The verdict of :func:`is_feasible` and, when infeasible, the LP's row multipliers y
    (y ≥ 0, Σ y = 1, yᵀ(A_i / scale_i) = 0), a Farkas certificate; None when the LP failed."""
    n = p.nz
    rhs = p.b + p.B @ theta
    scale = _row_scales(p, rhs)
    rows = np.hstack([p.A / scale[:, None], -np.ones((p.m, 1))])
    result = linprog_with_duals(np.r_[np.zeros(n), 1.0], rows, rhs / scale, np.r_[np.full(n, -np.inf), -1.0],
                                np.full(n + 1, np.inf))
    if result is None:
        return False, None
    x, y = result
    if x[-1] <= FEASIBILITY_TOL:
        return True, None
    return False, np.maximum(y, 0.0) / scale


class FeasibilityTest:
    """:func:`is_feasible` for one problem, which remembers the Farkas certificates of its LPs.

    A certificate w ≥ 0 with wᵀA = 0 bounds the LP of every θ from below: with the row scales s(θ),
    t*(θ) ≥ −wᵀ(b + Bθ) / wᵀs(θ). Where that bound exceeds ``FEASIBILITY_TOL`` the LP's verdict is
    "infeasible" without solving it; near one facet of the feasible set many points share a certificate.
    """

    def __init__(self, problem: MPQP) -> None:
        self.problem = problem
        self._certificates = np.zeros((0, problem.m))
        self._A = kernel_array(problem.A)
        self._b = kernel_array(problem.b)
        self._B = kernel_array(problem.B)
        self._row_max = kernel_array(np.abs(problem.A).max(axis=1, initial=0.0))
        self._row_sq = kernel_array(np.sum(problem.A**2, axis=1))

    def certainly_infeasible(self, theta: np.ndarray) -> bool:
        """Whether a remembered certificate proves the QP infeasible at θ (no LP is solved)."""
        if not self._certificates.shape[0]:
            return False
        p = self.problem
        rhs = p.b + p.B @ theta
        bound = -(self._certificates @ rhs) / (self._certificates @ _row_scales(p, rhs))
        return bool(np.any(bound > FEASIBILITY_TOL))

    def __call__(self, theta: np.ndarray) -> bool:
        if self.certainly_infeasible(theta):
            return False
        feasible, w = _feasibility_lp(self.problem, theta)
        if w is not None:
            self._remember(w)
        return feasible

    def proves_infeasible(self, w: np.ndarray, theta: np.ndarray) -> bool:
        """Whether w, a candidate Farkas certificate from elsewhere (the dual active-set method), proves
        the QP infeasible at θ by the bound above (compiled: the exploration asks it at every point the
        dual method finds infeasible, ~5 per region of MPQP1 #5, where numpy had taken 67 µs a call)."""
        return _certificate_bound(kernel_array(w), self._A, self._row_max, self._row_sq, self._b, self._B,
                                  kernel_array(theta), _CERTIFICATE_TOL) > FEASIBILITY_TOL

    def _remember(self, w: np.ndarray) -> None:
        if self._valid(w):
            self._certificates = np.vstack([self._certificates, w])

    def _valid(self, w: np.ndarray) -> bool:
        """w ≥ 0 with wᵀA zero to rounding: the bound holds for every z only then."""
        return _is_certificate(kernel_array(w), self._A, self._row_max, _CERTIFICATE_TOL)


@numba.njit(cache=True)
def _is_certificate(w: np.ndarray, A: np.ndarray, row_max: np.ndarray, tol: float) -> bool:
    """w ≥ 0, w ≠ 0 and max_j |(wᵀA)_j| ≤ tol · Σ_i w_i max_j |A_ij|."""
    m, n = A.shape
    weight = 0.0
    nonzero = False
    for i in range(m):
        if w[i] < 0.0:
            return False
        nonzero = nonzero or w[i] != 0.0
        weight += w[i] * row_max[i]
    if not nonzero:
        return False
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += w[i] * A[i, j]
        if abs(acc) > tol * weight:
            return False
    return True


@numba.njit(cache=True)
def _certificate_bound(w: np.ndarray, A: np.ndarray, row_max: np.ndarray, row_sq: np.ndarray, b: np.ndarray,
                       B: np.ndarray, theta: np.ndarray, tol: float) -> float:
    """The lower bound −wᵀ(b + Bθ) / wᵀs(θ) on the feasibility LP's t*(θ) that a certificate w gives
    (row scales s_i = |(A_i, b_i + B_iθ)|, 1 where that is 0); −inf when w is no certificate."""
    if not _is_certificate(w, A, row_max, tol):
        return -np.inf
    numerator = 0.0
    denominator = 0.0
    for i in range(b.size):
        rhs = b[i]
        for c in range(theta.size):
            rhs += B[i, c] * theta[c]
        scale = np.sqrt(row_sq[i] + rhs * rhs)
        numerator -= w[i] * rhs
        denominator += w[i] * (scale if scale > 0.0 else 1.0)
    return numerator / denominator
