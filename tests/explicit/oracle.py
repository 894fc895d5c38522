"""An independent online oracle for mp-QPs: solve the QP at one θ with piqp, and certify a z by KKT.

Nothing here uses services.explicit beyond reading the fields of an ``MPQP`` (H, f, F, A, b, B and
the parameter set), so it can judge the explicit solver without sharing its code.

    minimise  ½ zᵀ H z + (f + F θ)ᵀ z   subject to   A z ≤ b + B θ

* :func:`solve_qp` returns z*(θ) (or None when piqp reports the QP primal infeasible), polished
  by exact equality-constrained solves on piqp's active set when that lowers the KKT residual.
* :func:`feasibility_margin` is an LP (HiGHS) that says how far θ is from the boundary of the
  feasible parameter set, so that tests can skip points where "feasible" is a matter of rounding.
* :func:`kkt_residual` certifies that a candidate z is optimal: primal infeasibility, and the
  stationarity residual of the best non-negative multipliers on the (nearly) active rows (NNLS),
  which stays meaningful when the active rows are linearly dependent (LICQ failure).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import piqp
import scipy.optimize

#: piqp's absolute and relative stopping tolerances.
PIQP_EPS = 1e-11
#: Looser (eps, max_iter, check_duality_gap) tried in turn when piqp does not reach PIQP_EPS. The
#: duality-gap test stalls piqp when some rows have huge right-hand sides (MPQP1 has 1e7 "no limit"
#: rows); the answer is then judged by the KKT residual instead.
RETRIES = ((1e-9, 5000, True), (1e-7, 20000, True), (1e-9, 5000, False))
#: Slack (relative to the row scale) under which a row counts as active when polishing and certifying.
ACTIVE_SLACK = 1e-7
#: A polished candidate may cost at most this much more (relative) than piqp's own z: piqp may sit
#: slightly outside the feasible set at a lower cost, but a vertex at MPQP1's ±1e7 bounds costing 1e14
#: against −436 (#79) is not the optimum, however small its scaled KKT residual.
POLISH_COST_SLACK = 1e-4


@dataclass(frozen=True)
class QPData:
    """The QP at one θ in the form min ½zᵀHz + qᵀz s.t. G z ≤ h."""

    H: np.ndarray
    q: np.ndarray
    G: np.ndarray
    h: np.ndarray


def qp_at(problem, theta: np.ndarray) -> QPData:
    """The QP of ``problem`` (an MPQP) at the parameter ``theta``."""
    theta = np.asarray(theta, dtype=float).reshape(-1)
    H = np.asarray(problem.H, dtype=float)
    q = np.asarray(problem.f, dtype=float) + np.asarray(problem.F, dtype=float) @ theta
    G = np.asarray(problem.A, dtype=float).reshape(-1, H.shape[0])
    B = np.asarray(problem.B, dtype=float).reshape(G.shape[0], -1)
    h = np.asarray(problem.b, dtype=float) + B @ theta
    return QPData(H, q, G, h)


def in_parameter_set(problem, theta: np.ndarray, tol: float = 0.0) -> bool:
    """θ inside the box and A_theta θ ≤ b_theta (up to ``tol``, absolute)."""
    theta = np.asarray(theta, dtype=float).reshape(-1)
    if np.any(theta < problem.theta_min - tol) or np.any(theta > problem.theta_max + tol):
        return False
    A_theta = getattr(problem, "A_theta", None)
    if A_theta is not None and np.size(A_theta):
        return bool(np.all(np.asarray(A_theta) @ theta <= np.asarray(problem.b_theta) + tol))
    return True


class PiqpOracle:
    """Reusable piqp dense solver at tight tolerances (one instance per problem size is cheapest)."""

    def __init__(self, eps: float = PIQP_EPS, max_iter: int = 500) -> None:
        self.eps = eps
        self.max_iter = max_iter

    @staticmethod
    def _solver(eps: float, max_iter: int, gap: bool = True) -> piqp.DenseSolver:
        solver = piqp.DenseSolver()
        solver.settings.eps_abs = eps
        solver.settings.eps_rel = eps
        solver.settings.max_iter = max_iter
        solver.settings.check_duality_gap = gap
        solver.settings.verbose = False
        return solver

    def solve(self, qp: QPData) -> tuple[str, np.ndarray | None, np.ndarray | None]:
        """piqp on one QP: (status name, z, multipliers of G z ≤ h) with z = None unless solved.

        When piqp stops short of the tight tolerance (iteration limit, numerics), it is run again
        with looser ones (``RETRIES``); the KKT polish of :func:`solve_qp` restores the accuracy.
        """
        G = np.asfortranarray(qp.G) if qp.G.shape[0] else None
        h = qp.h if qp.G.shape[0] else None
        name = "PIQP_UNSOLVED"
        for eps, max_iter, gap in ((self.eps, self.max_iter, True), *RETRIES):
            solver = self._solver(eps, max_iter, gap)
            solver.setup(np.asfortranarray(qp.H), qp.q, None, None, G, None, h)
            status = solver.solve()
            name = status.name
            if status == piqp.Status.PIQP_SOLVED:
                lam = np.array(solver.result.z_u, dtype=float) if qp.G.shape[0] else np.zeros(0)
                return name, np.array(solver.result.x, dtype=float), lam
            if status == piqp.Status.PIQP_PRIMAL_INFEASIBLE:
                break
        return name, None, None


_DEFAULT = PiqpOracle()


def qp_cost(qp: QPData, z: np.ndarray) -> float:
    """The cost ½ zᵀHz + qᵀz of the QP at one θ (q = f + Fθ)."""
    return float(0.5 * z @ qp.H @ z + qp.q @ z)


def _row_scale(G: np.ndarray, h: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(np.linalg.norm(G, axis=1), np.abs(h)), 1.0)


def kkt_residual(problem, theta: np.ndarray, z: np.ndarray) -> float:
    """A scale-free certificate of optimality of z at θ (0 for the exact optimiser).

    The maximum of (i) the worst relative violation of A z ≤ b + Bθ and (ii) the relative
    stationarity residual min_{λ ≥ 0} ‖Hz + q + G_Aᵀλ‖ over the rows within ``ACTIVE_SLACK`` of
    active, solved by NNLS so that dependent active rows cause no trouble. Inactive rows get zero
    multipliers, so complementarity holds by construction.
    """
    qp = qp_at(problem, theta)
    z = np.asarray(z, dtype=float).reshape(-1)
    scale = _row_scale(qp.G, qp.h) * max(1.0, float(np.linalg.norm(z)))
    slack = (qp.h - qp.G @ z) / scale if qp.G.shape[0] else np.zeros(0)
    primal = float(max(0.0, -slack.min())) if slack.size else 0.0
    grad = qp.H @ z + qp.q
    active = np.flatnonzero(slack <= ACTIVE_SLACK) if slack.size else np.zeros(0, dtype=int)
    if active.size:
        _, stationarity = scipy.optimize.nnls(-qp.G[active].T, grad)
    else:
        stationarity = float(np.linalg.norm(grad))
    gscale = max(1.0, float(np.linalg.norm(qp.q)), float(np.linalg.norm(qp.H @ z)))
    return max(primal, float(stationarity) / gscale)


def _polish(problem, theta: np.ndarray, qp: QPData, z: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Solve the KKT equations exactly on candidate active sets read from piqp's z and multipliers.

    Candidates: rows whose multiplier exceeds their slack (complementarity), rows within
    ``ACTIVE_SLACK`` or 1e-5 of active, and the k rows of least slack for k = 1 … nz. The last catch
    piqp's answers on rows with 1e7 right-hand sides, where its relative tolerance leaves an active
    row slack by ~1e-3 along a flat direction of H (MPQP1 #50: z off by 4.6e-4). A candidate replaces
    z only when its KKT residual (:func:`kkt_residual`) is smaller than z's own and its cost is not
    above z's by more than ``POLISH_COST_SLACK`` (relative): the residual is scaled by ‖z‖, so alone it
    can pass a far vertex on 1e7 bounds. Polishing never makes the answer worse.
    """
    if not qp.G.shape[0]:
        return np.linalg.solve(qp.H, -qp.q)
    scale = _row_scale(qp.G, qp.h)
    slack = (qp.h - qp.G @ z) / scale
    nz = qp.H.shape[0]
    best, best_residual = z, kkt_residual(problem, theta, z)
    cost_ceiling = qp_cost(qp, z) + POLISH_COST_SLACK * max(1.0, abs(qp_cost(qp, z)))
    candidates = {tuple(np.flatnonzero(lam * scale > np.maximum(slack, 0.0)))}
    candidates |= {tuple(np.flatnonzero(slack <= tol)) for tol in (ACTIVE_SLACK, 1e-5)}
    order = np.argsort(slack, kind="stable")
    candidates |= {tuple(np.sort(order[:k])) for k in range(1, min(nz, order.size) + 1)}
    for active in candidates:
        active = np.array(active, dtype=int)
        GA = qp.G[active]
        kkt = np.block([[qp.H, GA.T], [GA, np.zeros((active.size, active.size))]])
        rhs = np.concatenate([-qp.q, qp.h[active]])
        candidate = np.linalg.lstsq(kkt, rhs, rcond=None)[0][:nz]
        residual = kkt_residual(problem, theta, candidate)
        if residual < best_residual and qp_cost(qp, candidate) <= cost_ceiling:
            best, best_residual = candidate, residual
    return best


def solve_qp(problem, theta: np.ndarray, oracle: PiqpOracle | None = None) -> np.ndarray | None:
    """z*(θ) by piqp at tight tolerances, or None when θ is outside the parameter set or the QP is infeasible.

    When piqp neither solves nor proves infeasibility (it can run into its iteration limit on an
    infeasible QP), the HiGHS feasibility LP decides: a negative margin means infeasible; otherwise
    this raises, so a numerical failure of the oracle is never mistaken for infeasibility.
    """
    theta = np.asarray(theta, dtype=float).reshape(-1)
    if not in_parameter_set(problem, theta):
        return None
    qp = qp_at(problem, theta)
    status, z, lam = (oracle or _DEFAULT).solve(qp)
    if status == "PIQP_PRIMAL_INFEASIBLE":
        return None
    if z is None:
        margin = feasibility_margin(problem, theta)
        if margin < 0:
            return None
        raise RuntimeError(f"piqp did not solve the feasible QP at θ={theta.tolist()} "
                           f"(LP margin {margin:.3g}): {status}")
    return _polish(problem, theta, qp, z, lam)


def feasibility_margin(problem, theta: np.ndarray) -> float:
    """max t s.t. G z + t·‖G_i‖ ≤ h (t ≤ 1): > 0 strictly feasible, < 0 infeasible, ≈ 0 on the boundary.

    Rows are normalised by their norm (rows with G_i = 0 by 1), so t is a distance-like margin in z
    for ordinary rows. Solved by scipy's HiGHS, independently of piqp.
    """
    qp = qp_at(problem, theta)
    if not qp.G.shape[0]:
        return 1.0
    nz = qp.H.shape[0]
    norms = np.linalg.norm(qp.G, axis=1)
    norms = np.where(norms > 0, norms, 1.0)
    A_ub = np.hstack([qp.G / norms[:, None], np.ones((qp.G.shape[0], 1))])
    b_ub = qp.h / norms
    cost = np.zeros(nz + 1)
    cost[-1] = -1.0
    bounds = [(None, None)] * nz + [(None, 1.0)]
    res = scipy.optimize.linprog(cost, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
    if res.status != 0:
        where = np.asarray(theta).tolist()
        raise RuntimeError(f"HiGHS failed on the feasibility LP at θ={where}: {res.message}")
    return float(res.x[-1])


def relative_error(z: np.ndarray, reference: np.ndarray) -> float:
    """max_i |z_i − ref_i| / max(1, ‖ref‖_∞): the 'relative' of the property tests."""
    z = np.asarray(z, dtype=float)
    reference = np.asarray(reference, dtype=float)
    return float(np.max(np.abs(z - reference)) / max(1.0, float(np.max(np.abs(reference)))))
