"""The same QP solved online at one θ, with piqp: the exploration's fallback and the validation oracle."""

from __future__ import annotations

import numpy as np
import piqp

from ._lp import linprog
from ._settings import FEASIBILITY_TOL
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
        # piqp's infeasibility verdicts and its iteration limit both happen near the boundary of the
        # feasible set, and on badly scaled rows (MPQP1 has right-hand sides of 1e7) a false
        # "infeasible" would cut the feasible set short. An LP decides; an unsolved z from a feasible QP
        # is still returned, since the exploration checks every region it builds from it.
        if is_feasible(p, theta):
            return np.array(self._solver.result.x)
        return None


def is_feasible(p: MPQP, theta: np.ndarray) -> bool:
    """Whether some z satisfies A z ≤ b + Bθ, by the LP  min t  s.t.  A z − t ≤ b + Bθ,  t ≥ −1.

    Each row is first divided by the norm of (A_i, b_i + B_iθ), so the slack t is relative to that row
    alone: MPQP1 mixes rows of order 1 with right-hand sides of 1e7.
    """
    n = p.nz
    rhs = p.b + p.B @ theta
    scale = np.sqrt(np.sum(p.A**2, axis=1) + rhs**2)
    scale = np.where(scale > 0, scale, 1.0)
    x = linprog(np.r_[np.zeros(n), 1.0], np.hstack([p.A / scale[:, None], -np.ones((p.m, 1))]),
                rhs / scale, np.r_[np.full(n, -np.inf), -1.0], np.full(n + 1, np.inf))
    return x is not None and x[-1] <= FEASIBILITY_TOL
