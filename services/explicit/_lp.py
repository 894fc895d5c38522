"""Small dense LPs through HiGHS' own Python binding.

scipy's ``linprog`` wraps the same solver but spends most of a small LP's time validating its
arguments (about ten times the solve itself on the polytopes met here), and the exploration solves
one or more LPs per region.
"""

from __future__ import annotations

import threading

import highspy
import numpy as np
from highspy import _core as highs_core

_INF = highspy.kHighsInf
_local = threading.local()


def _quiet_solver() -> highs_core._Highs:
    """A HiGHS instance for the small dense LPs here."""
    # The bare binding: highspy.Highs adds a banner on stdout and callback plumbing per solve.
    solver = highs_core._Highs()
    solver.setOptionValue("output_flag", False)
    # Presolve costs more than it saves on LPs of a few dozen dense rows (measured: half the time).
    solver.setOptionValue("presolve", "off")
    return solver


def _solver() -> highs_core._Highs:
    solver = getattr(_local, "solver", None)
    if solver is None:
        solver = _quiet_solver()
        _local.solver = solver
    return solver


def linprog(
    cost: np.ndarray,
    A_ub: np.ndarray,
    b_ub: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    A_eq: np.ndarray | None = None,
    b_eq: np.ndarray | None = None,
) -> np.ndarray | None:
    """argmin costᵀx s.t. A_ub x ≤ b_ub, A_eq x = b_eq, lower ≤ x ≤ upper (±inf allowed).

    Returns None unless HiGHS reports an optimum (infeasible, unbounded or failed).
    """
    solution = _solve(cost, A_ub, b_ub, lower, upper, A_eq, b_eq)
    return None if solution is None else np.array(solution.col_value)


def linprog_with_duals(
    cost: np.ndarray, A_ub: np.ndarray, b_ub: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """As :func:`linprog` (inequalities only), with the rows' multipliers y ≥ 0 of the optimum:
    cost + A_ubᵀ y = 0 on the free columns, as the minimiser's Lagrangian reads."""
    solution = _solve(cost, A_ub, b_ub, lower, upper, None, None)
    if solution is None:
        return None
    # HiGHS reports ∂(optimal cost)/∂b_ub, which is −y for rows A_ub x ≤ b_ub.
    return np.array(solution.col_value), -np.array(solution.row_dual)


class FixedPolytopeLP:
    """min costᵀx over one fixed polyhedron {A_ub x ≤ b_ub} (free x), for many costs.

    The model is passed to HiGHS once and only the cost changes between solves, so each solve starts
    from the previous optimal basis, still primal feasible: a few pivots, where building and solving
    the LP afresh took ~0.8 ms (MPQP1 #7: 1831 supports of its feasible set).
    """

    def __init__(self, A_ub: np.ndarray, b_ub: np.ndarray) -> None:
        self._n = A_ub.shape[1]
        self._columns = np.arange(self._n, dtype=np.int32)
        self._solver = _quiet_solver()
        self._solver.passModel(_model(np.zeros(self._n), A_ub, np.full(A_ub.shape[0], -_INF),
                                      np.asarray(b_ub, dtype=float), np.full(self._n, -_INF),
                                      np.full(self._n, _INF)))

    def __call__(self, cost: np.ndarray) -> np.ndarray | None:
        """The minimiser, or None unless HiGHS reports an optimum."""
        self._solver.changeColsCost(self._n, self._columns, np.asarray(cost, dtype=float))
        self._solver.run()
        if self._solver.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return None
        return np.array(self._solver.getSolution().col_value)


def _model(cost: np.ndarray, rows: np.ndarray, row_lower: np.ndarray, row_upper: np.ndarray,
           col_lower: np.ndarray, col_upper: np.ndarray) -> highspy.HighsLp:
    """The HiGHS model min costᵀx s.t. row_lower ≤ rows x ≤ row_upper, col_lower ≤ x ≤ col_upper."""
    n = cost.size
    lp = highspy.HighsLp()
    lp.num_col_ = n
    lp.num_row_ = rows.shape[0]
    lp.col_cost_ = np.asarray(cost, dtype=float)
    lp.col_lower_ = col_lower
    lp.col_upper_ = col_upper
    lp.row_lower_ = row_lower
    lp.row_upper_ = row_upper
    matrix = lp.a_matrix_
    matrix.format_ = highspy.MatrixFormat.kRowwise
    matrix.num_col_ = n
    matrix.num_row_ = rows.shape[0]
    matrix.start_ = np.arange(0, rows.size + 1, n, dtype=np.int32)
    matrix.index_ = np.tile(np.arange(n, dtype=np.int32), rows.shape[0])
    matrix.value_ = np.ascontiguousarray(rows, dtype=float).ravel()
    return lp


def _solve(
    cost: np.ndarray,
    A_ub: np.ndarray,
    b_ub: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    A_eq: np.ndarray | None,
    b_eq: np.ndarray | None,
) -> highspy.HighsSolution | None:
    rows = A_ub if A_eq is None else np.vstack([A_ub, A_eq])
    row_lower = np.full(A_ub.shape[0], -_INF)
    row_upper = np.asarray(b_ub, dtype=float)
    if A_eq is not None:
        row_lower = np.concatenate([row_lower, b_eq])
        row_upper = np.concatenate([row_upper, b_eq])
    lp = _model(cost, rows, row_lower, row_upper, np.where(np.isfinite(lower), lower, -_INF),
                np.where(np.isfinite(upper), upper, _INF))
    solver = _solver()
    solver.clearModel()
    solver.passModel(lp)
    solver.run()
    if solver.getModelStatus() != highspy.HighsModelStatus.kOptimal:
        return None
    return solver.getSolution()
