"""The same QP solved online at one θ, with piqp: the exploration's fallback and the validation oracle."""

from __future__ import annotations

import numpy as np
import piqp
from scipy.optimize import linprog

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
    result = linprog(
        np.r_[np.zeros(n), 1.0],
        A_ub=np.hstack([p.A, -np.ones((p.m, 1))]),
        b_ub=p.b + p.B @ theta,
        bounds=[(None, None)] * n + [(None, None)],
        method="highs",
    )
    if result.status == 0 and result.x[-1] <= 1e-9:
        return z
    return None
