"""z*(θ) at one θ by a compiled dual active-set method (Goldfarb & Idnani, 1983): the exploration's QP.

The QP of the mp-QP at θ is  min ½ zᵀHz + cᵀz  s.t.  A z ≤ h,  with c = f + Fθ and h = b + Bθ. The
method works on its dual through G = A H⁻¹ Aᵀ, which the problem fixes once. From the unconstrained
minimiser z₀ = −H⁻¹c, a working set W of linearly independent rows with multipliers λ_W ≥ 0 gives

    z = z₀ − H⁻¹ A_Wᵀ λ_W,      A z − h = v − G_{:,W} λ_W,      v = A z₀ − h,

so the constraint values move in m-space alone. The most violated row p joins W: its multiplier t
grows, the others move by r = −G_WW⁻¹ G_Wp per unit of t, and the violation of p falls by the Schur
complement g_p = G_pp + G_pWᵀ r per unit. A multiplier of W that reaches zero first leaves W (a partial
step); otherwise p becomes tight and joins. Where g_p vanishes, a_p is a combination of the rows of W;
if no multiplier then decreases, w = (1 on p, r on W) ≥ 0 has wᵀA = 0 and wᵀh < 0, a Farkas
certificate that the QP is infeasible.

The dual objective grows at every step, so W never repeats in exact arithmetic; in floating point an
iteration limit and a final check of the KKT conditions guard the result. The final z comes from λ_W
solved from G_WW; where that z fails the check, from the KKT system of W in plain coordinates. Anything
the method does not settle is left to :class:`~services.explicit.online.PointSolver`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg

from ._settings import (
    ACTIVE_CANDIDATE_SLACK,
    ACTIVE_SUPPORT_MULTIPLIER,
    DUAL_QP_COMBINATION,
    DUAL_QP_DEPENDENT,
    DUAL_QP_FEASIBILITY,
    DUAL_QP_ITERATIONS_PER_ROW,
    DUAL_QP_MULTIPLIER,
)
from .active_set import kkt_matrix
from .polytope import kernel_array, solve_dense
from .problem import MPQP

#: Statuses of :func:`_dual_active_set`.
OPTIMAL, INFEASIBLE, UNSETTLED = 1, 0, -1


@dataclass(frozen=True)
class DualResult:
    """One solve: ``status`` (OPTIMAL, INFEASIBLE or UNSETTLED); z* when OPTIMAL; ``active``, the
    optimal active set when it is strictly complementary (else None, and the caller reads one off z);
    ``certificate``, w ≥ 0 over the rows with wᵀA ≈ 0, when INFEASIBLE."""

    status: int
    z: np.ndarray | None
    active: tuple[int, ...] | None
    certificate: np.ndarray | None


class DualActiveSetQP:
    """The QP of one mp-QP at any θ, by the dual active-set method of the module docstring."""

    def __init__(self, problem: MPQP) -> None:
        self.problem = problem
        chol = scipy.linalg.cho_factor(problem.H)
        self._Hinv_A = kernel_array(scipy.linalg.cho_solve(chol, problem.A.T))  # (nz, m)
        self._G = kernel_array(problem.A @ self._Hinv_A)
        self._z0_f = kernel_array(-scipy.linalg.cho_solve(chol, problem.f))
        self._z0_F = kernel_array(-scipy.linalg.cho_solve(chol, problem.F))
        self._A = kernel_array(problem.A)
        self._A_abs = np.abs(self._A)
        self._b = kernel_array(problem.b)
        self._B = kernel_array(problem.B)
        self._H = kernel_array(problem.H)
        self._f = kernel_array(problem.f)
        self._F = kernel_array(problem.F)
        self._max_iter = DUAL_QP_ITERATIONS_PER_ROW * (problem.m + problem.nz) + 10

    @property
    def gram(self) -> np.ndarray:
        """G = A H⁻¹ Aᵀ, the constraints' Gram matrix in the metric of H⁻¹."""
        return self._G

    def __call__(self, theta: np.ndarray) -> DualResult:
        status, strict, solution, active = _dual_active_set_packed(
            self._G, self._Hinv_A, self._A, self._A_abs, self._b, self._B, self._H, self._f, self._F,
            self._z0_f, self._z0_F, np.ascontiguousarray(theta, dtype=float), self._max_iter,
            DUAL_QP_FEASIBILITY, DUAL_QP_DEPENDENT, DUAL_QP_COMBINATION, DUAL_QP_MULTIPLIER,
            ACTIVE_CANDIDATE_SLACK, ACTIVE_SUPPORT_MULTIPLIER)
        if status == OPTIMAL:
            return DualResult(OPTIMAL, solution, tuple(active.tolist()) if strict else None, None)
        if status == INFEASIBLE:
            return DualResult(INFEASIBLE, None, None, solution)
        return DualResult(UNSETTLED, None, None, None)


@numba.njit(cache=True)
def _cholesky_solve(G, W, k, rhs, L, out):
    """out = G_WW⁻¹ rhs by a Cholesky factor L of G_WW (recomputed: k ≤ nz is small); False when G_WW
    is not numerically positive definite."""
    for i in range(k):
        for j in range(i + 1):
            acc = G[W[i], W[j]]
            for s in range(j):
                acc -= L[i, s] * L[j, s]
            if i == j:
                if acc <= 0.0:
                    return False
                L[i, i] = np.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    for i in range(k):
        acc = rhs[i]
        for s in range(i):
            acc -= L[i, s] * out[s]
        out[i] = acc / L[i, i]
    for i in range(k - 1, -1, -1):
        acc = out[i]
        for s in range(i + 1, k):
            acc -= L[s, i] * out[s]
        out[i] = acc / L[i, i]
    return True


@numba.njit(cache=True)
def _rows_transposed(A, W, k):
    """A_Wᵀ, the rows W[:k] of A as columns."""
    out = np.empty((A.shape[1], k))
    for j in range(k):
        for c in range(A.shape[1]):
            out[c, j] = A[W[j], c]
    return out


@numba.njit(cache=True)
def _is_combination(A, p, W, k, r, tol):
    """Whether a_p + Σ_j r_j a_{W[j]} vanishes, to ``tol`` times the largest sum of its terms' sizes."""
    worst = 0.0
    size = 0.0
    for c in range(A.shape[1]):
        acc = A[p, c]
        magnitude = abs(A[p, c])
        for j in range(k):
            acc += r[j] * A[W[j], c]
            magnitude += abs(r[j] * A[W[j], c])
        worst = max(worst, abs(acc))
        size = max(size, magnitude)
    return worst <= tol * size


@numba.njit(cache=True)
def _dual_active_set_packed(G, Hinv_A, A, A_abs, b, B, H, f, F, z0_f, z0_F, theta, max_iter, feas_tol,
                            dep_tol, combination_tol, mult_tol, candidate_slack, support_multiplier):
    """:func:`_dual_active_set` answering (status, strict, z when optimal else the certificate, W
    ascending): each array a kernel returns costs ~1 µs to hand back, a tenth of a solve."""
    status, z, W, k, certificate, strict = _dual_active_set(
        G, Hinv_A, A, A_abs, b, B, H, f, F, z0_f, z0_F, theta, max_iter, feas_tol, dep_tol, combination_tol,
        mult_tol, candidate_slack, support_multiplier)
    return status, strict, z if status == OPTIMAL else certificate, np.sort(W[:k])


@numba.njit(cache=True)
def _dual_active_set(G, Hinv_A, A, A_abs, b, B, H, f, F, z0_f, z0_F, theta, max_iter, feas_tol, dep_tol,
                     combination_tol, mult_tol, candidate_slack, support_multiplier):
    """The method of the module docstring. Returns (status, z, W, |W|, certificate, strict)."""
    m, nz = A.shape
    nt = theta.size
    z0 = z0_f.copy()
    for i in range(nz):
        for j in range(nt):
            z0[i] += z0_F[i, j] * theta[j]
    h = b.copy()
    for i in range(m):
        for j in range(nt):
            h[i] += B[i, j] * theta[j]
    W = np.empty(nz, np.int64)
    lam = np.zeros(nz)
    in_w = np.zeros(m, np.bool_)
    r = np.zeros(nz)
    rhs = np.zeros(nz)
    L = np.zeros((nz, nz))
    certificate = np.zeros(m)
    z = z0.copy()
    k = 0
    iterations = 0
    while iterations < max_iter:
        # The violations are measured afresh from z, on the scale of the final KKT check below.
        p = -1
        worst = feas_tol
        viol_p = 0.0
        for i in range(m):
            if in_w[i]:
                continue
            value = -h[i]
            size = 1.0 + abs(h[i])
            for c in range(nz):
                value += A[i, c] * z[c]
                size += A_abs[i, c] * abs(z[c])
            if value > worst * size:
                worst = value / size
                p = i
                viol_p = value
        if p < 0:
            break
        t_p = 0.0
        joined = False
        while not joined and iterations < max_iter:
            iterations += 1
            for j in range(k):
                rhs[j] = -G[W[j], p]
            if not _cholesky_solve(G, W, k, rhs, L, r):
                return UNSETTLED, z0, W, k, certificate, False
            schur = G[p, p]
            for j in range(k):
                schur += G[p, W[j]] * r[j]
            # nz rows of W span every row, and a_p = −A_Wᵀ r is solved in plain coordinates: G_WW is
            # then as ill-conditioned as H and its r can be far off (MPQP1 #51). A small g_p is
            # confirmed there as well, since the metric of H⁻¹ can make a row far from the span of W
            # look dependent (MPQP1 #7, H from 3e-4 to 116).
            dependent = k == nz
            if dependent:
                solved, r_plain = solve_dense(_rows_transposed(A, W, k), -A[p])
                if not solved:
                    return UNSETTLED, z0, W, k, certificate, False
                r[:k] = r_plain
            elif schur <= dep_tol * G[p, p]:
                dependent = _is_combination(A, p, W, k, r, combination_tol)
            t1 = np.inf
            q = -1
            for j in range(k):
                if r[j] < 0.0:
                    ratio = lam[j] / -r[j]
                    if ratio < t1:
                        t1 = ratio
                        q = j
            if dependent and q < 0:
                # The certificate's weights, solved again in plain coordinates (least squares), so
                # that wᵀA vanishes to rounding and FeasibilityTest can accept it; where that makes a
                # weight negative, the method's own r stands (and the check decides).
                if k:
                    r_plain = np.linalg.lstsq(_rows_transposed(A, W, k), -A[p].copy())[0]
                    if np.all(r_plain >= 0.0):
                        r[:k] = r_plain
                certificate[p] = 1.0
                for j in range(k):
                    certificate[W[j]] = r[j]
                return INFEASIBLE, z0, W, k, certificate, False
            if dependent:
                t2 = np.inf
            elif schur <= 0.0:
                # g_p rounds to zero or below, yet a_p is no combination of W's rows in plain
                # coordinates: the primal step has no length (MPQP1 #24, g_p = 0.0 exactly). Only a
                # dual step can go on; without one the method leaves the point to the fallback.
                if q < 0:
                    return UNSETTLED, z0, W, k, certificate, False
                t2 = np.inf
            else:
                t2 = viol_p / schur
            t = min(t1, t2)
            if t > 0.0:
                # z moves by −t H⁻¹(a_p + A_Wᵀ r); the violation of p falls by t g_p.
                for c in range(nz):
                    change = Hinv_A[c, p]
                    for j in range(k):
                        change += Hinv_A[c, W[j]] * r[j]
                    z[c] -= t * change
                for j in range(k):
                    lam[j] += t * r[j]
                t_p += t
                viol_p -= t * schur
            if t2 <= t1:
                W[k] = p
                lam[k] = t_p
                in_w[p] = True
                k += 1
                joined = True
            else:
                in_w[W[q]] = False
                for j in range(q, k - 1):
                    W[j] = W[j + 1]
                    lam[j] = lam[j + 1]
                k -= 1
    else:
        return UNSETTLED, z0, W, k, certificate, False
    # W tight exactly: λ_W from G_WW λ_W = v_W, which also clears the drift of the updates.
    for j in range(k):
        acc = -h[W[j]]
        for c in range(nz):
            acc += A[W[j], c] * z0[c]
        rhs[j] = acc
    if _cholesky_solve(G, W, k, rhs, L, lam):
        z[:] = z0
        for j in range(k):
            for c in range(nz):
                z[c] -= Hinv_A[c, W[j]] * lam[j]
        optimal, strict = _kkt_verdict(A, A_abs, H, f, F, theta, h, z, W, k, lam, in_w, feas_tol, mult_tol,
                                       candidate_slack, support_multiplier)
        if optimal:
            return OPTIMAL, z, W, k, certificate, strict
    # G_WW is as ill-conditioned as H can make it, and z from its λ_W can miss rows of W by more than the
    # check allows: 5143 of MPQP1 #51's first 19 994 point solves, 1529 of #24's 28 607. The KKT system
    # of W in plain coordinates settled all of #24's and all but one of #51's.
    if k == 0 or not _kkt_solve(H, f, F, A, theta, h, W, k, z, lam):
        return UNSETTLED, z0, W, k, certificate, False
    optimal, strict = _kkt_verdict(A, A_abs, H, f, F, theta, h, z, W, k, lam, in_w, feas_tol, mult_tol,
                                   candidate_slack, support_multiplier)
    if not optimal:
        return UNSETTLED, z0, W, k, certificate, False
    return OPTIMAL, z, W, k, certificate, strict


@numba.njit(cache=True)
def _kkt_solve(H, f, F, A, theta, h, W, k, z, lam):
    """z and λ_W from [H A_Wᵀ; A_W 0] (z, λ_W) = (−f − Fθ, h_W), in place; False when the elimination
    finds the system singular."""
    nz = H.shape[0]
    rhs = np.empty(nz + k)
    for a in range(nz):
        acc = -f[a]
        for e in range(theta.size):
            acc -= F[a, e] * theta[e]
        rhs[a] = acc
    for j in range(k):
        rhs[nz + j] = h[W[j]]
    solved, x = solve_dense(kkt_matrix(H, A, W[:k]), rhs)
    if solved:
        z[:] = x[:nz]
        lam[:k] = x[nz:]
    return solved


@numba.njit(cache=True)
def _kkt_verdict(A, A_abs, H, f, F, theta, h, z, W, k, lam, in_w, feas_tol, mult_tol, candidate_slack,
                 support_multiplier):
    """The KKT check of (z, λ_W): (every row primal feasible and λ_W ≥ 0, to the tolerances; whether W
    is strictly complementary, no multiplier of it negligible and no row outside it near-tight)."""
    m, nz = A.shape
    strict = True
    gradient_big = 1.0
    for c in range(nz):
        g = f[c]
        for e in range(nz):
            g += H[c, e] * z[e]
        for e in range(theta.size):
            g += F[c, e] * theta[e]
        gradient_big = max(gradient_big, abs(g))
    for j in range(k):
        if lam[j] < -mult_tol * gradient_big:
            return False, False
        if lam[j] <= support_multiplier * gradient_big:
            strict = False
    for i in range(m):
        value = 0.0
        size = 0.0
        for c in range(nz):
            value += A[i, c] * z[c]
            size += A_abs[i, c] * abs(z[c])
        slack = h[i] - value
        row_scale = 1.0 + abs(h[i]) + size
        if slack < -feas_tol * row_scale:
            return False, False
        if not in_w[i] and slack <= candidate_slack * row_scale:
            strict = False
    return True, strict
