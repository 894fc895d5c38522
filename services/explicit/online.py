"""The same QP solved online at one θ, with piqp: the exploration's fallback and the validation oracle."""

from __future__ import annotations

import numpy as np
import piqp

from ._lp import linprog
from .problem import MPQP

#: piqp tolerances for point solves; tight, because the active set is read off the solution.
PIQP_EPS = 1e-11


class PointSolver:
    """Solves  min ½ zᵀHz + (f+Fθ)ᵀz  s.t.  A z ≤ b + Bθ  at one θ with a reused piqp workspace."""

    def __init__(self, problem: MPQP) -> None:
        self.problem = problem
        self._solver: piqp.DenseSolver | None = None

    def __call__(self, theta: np.ndarray) -> np.ndarray | None:
        """The optimiser z*(θ), or None when the QP is infeasible at θ."""
        p = self.problem
        c = p.f + p.F @ theta
        h_u = p.b + p.B @ theta
        if self._solver is None:
            self._solver = piqp.DenseSolver()
            s = self._solver.settings
            s.eps_abs = PIQP_EPS
            s.eps_rel = PIQP_EPS
            s.max_iter = 500
            if p.m:
                self._solver.setup(np.asfortranarray(p.H), c, G=np.asfortranarray(p.A), h_u=h_u)
            else:
                self._solver.setup(np.asfortranarray(p.H), c)
        elif p.m:
            self._solver.update(c=c, h_u=h_u)
        else:
            self._solver.update(c=c)
        status = self._solver.solve()
        if status == piqp.PIQP_SOLVED:
            return np.array(self._solver.result.x)
        if status in (piqp.PIQP_PRIMAL_INFEASIBLE, piqp.PIQP_DUAL_INFEASIBLE):
            return None
        # Near the boundary of the feasible set piqp may stop at its iteration limit; an LP decides.
        return _feasible_point_or_none(p, theta, np.array(self._solver.result.x))


def _feasible_point_or_none(p: MPQP, theta: np.ndarray, z: np.ndarray) -> np.ndarray | None:
    n = p.nz
    # min t s.t. A z − t ≤ b + Bθ, t ≥ −1: the QP is feasible iff t* ≤ 0.
    x = linprog(np.r_[np.zeros(n), 1.0], np.hstack([p.A, -np.ones((p.m, 1))]), p.b + p.B @ theta,
                np.r_[np.full(n, -np.inf), -1.0], np.full(n + 1, np.inf))
    if x is not None and x[-1] <= 1e-9:
        return z
    return None
