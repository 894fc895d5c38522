"""The linear algebra of one candidate active set of the mp-QP.

For an active set 𝒜 with linearly independent rows A_𝒜 (LICQ) the KKT conditions
    H z + f + F θ + A_𝒜ᵀ λ = 0,      A_𝒜 z = b_𝒜 + B_𝒜 θ
are linear in (z, λ) and θ: with the KKT matrix 𝒦 = [[H, A_𝒜ᵀ], [A_𝒜, 0]],
    [K; L] = 𝒦⁻¹ [−F; B_𝒜],      [k; l] = 𝒦⁻¹ [−f; b_𝒜],      z(θ) = K θ + k,  λ(θ) = L θ + l,
and the critical region is where the other rows stay feasible and the multipliers non-negative:
    (A_𝒩 K − B_𝒩) θ ≤ b_𝒩 − A_𝒩 k,      −L θ ≤ l.
𝒦 is factored directly (LU with partial pivoting), not through the Schur complement A_𝒜 H⁻¹ A_𝒜ᵀ:
forming that matrix squares the conditioning of nearly dependent active rows (MPQP1 #21, 𝒜 = {16, 17,
19}: its condition number 6e10 left z off by 4e-5, while the KKT solve is exact to rounding).
The value function is J*(θ) = ½ zᵀ H z + (f + F θ)ᵀ z evaluated on z(θ).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.optimize

from ._settings import ACTIVE_CANDIDATE_SLACK, ACTIVE_SUPPORT_MULTIPLIER, LICQ_SCREEN, LICQ_TOL
from .polytope import kernel_array
from .problem import MPQP


@dataclass(frozen=True)
class ActiveSetLaw:
    """Affine optimiser and multipliers of one active set, and the inequalities of its region.

    ``rows_A θ ≤ rows_b`` lists the primal rows (one per inactive constraint, ascending) then the
    dual rows (one per active constraint, in the order of ``active``). The arrays are views of one
    buffer, which the compiled kernel fills (each array it returned separately cost ~1 µs to hand
    back, more than half of a law).
    """

    active: tuple[int, ...]
    K: np.ndarray
    k: np.ndarray
    L: np.ndarray
    l: np.ndarray
    rows_A: np.ndarray
    rows_b: np.ndarray
    head: np.ndarray  # K, k, L, l flattened in that order (one view): the rest follows from them


class ActiveSetAlgebra:
    """The laws, LICQ tests and value functions of the active sets of one (scaled) problem."""

    def __init__(self, problem: MPQP) -> None:
        self.problem = problem
        self._H = kernel_array(problem.H)
        self._f = kernel_array(problem.f)
        self._F = kernel_array(problem.F)
        self._A = kernel_array(problem.A)
        self._B = kernel_array(problem.B)
        self._b = kernel_array(problem.b)
        self._m, self._nt, self._nz = problem.m, problem.ntheta, problem.nz

    def independent(self, active: tuple[int, ...]) -> bool:
        """LICQ: the active rows of A are linearly independent."""
        if not active:
            return True
        if len(active) > self.problem.nz:
            return False
        return _independent_rows(self._A, np.array(active, dtype=np.int64), LICQ_TOL)

    def law(self, active: tuple[int, ...]) -> ActiveSetLaw:
        """Optimiser, multipliers and region inequalities of ``active`` (which must satisfy LICQ)."""
        packed = _law_arrays(np.array(active, dtype=np.int64), self._H, self._f, self._F, self._A, self._B,
                             self._b)
        return self._views(active, packed)

    def law_from_head(self, active: tuple[int, ...], head: np.ndarray) -> ActiveSetLaw:
        """:meth:`law` of ``active`` from its head, (K, k, L, l) flattened as ``ActiveSetLaw.head`` holds
        them (another process's, say): the region's rows are rewritten from them by the same
        arithmetic, so the law is the same to the bit."""
        packed = _law_from_head(np.array(active, dtype=np.int64), self._A, self._B, self._b, head)
        return self._views(active, packed)

    def _views(self, active: tuple[int, ...], packed: np.ndarray) -> ActiveSetLaw:
        na, m, nt, nz = len(active), self._m, self._nt, self._nz
        # Views in the kernel's order: K, k, L, l, rows_A, rows_b (each C-contiguous).
        e1 = nz * nt
        e2 = e1 + nz
        e3 = e2 + na * nt
        e4 = e3 + na
        e5 = e4 + m * nt
        return ActiveSetLaw(tuple(active), packed[:e1].reshape(nz, nt), packed[e1:e2],
                            packed[e2:e3].reshape(na, nt), packed[e3:e4], packed[e4:e5].reshape(m, nt),
                            packed[e5:], packed[:e4])

    def value_functions(self, K: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Q_v, q_v, c_v) of J*(θ) = ½ θᵀ Q_v θ + q_vᵀ θ + c_v on the regions of the laws z = K_r θ + k_r,
        stacked: K (R, nz, nθ), k (R, nz) → Q_v (R, nθ, nθ), q_v (R, nθ), c_v (R,)."""
        return _value_functions(kernel_array(K), kernel_array(k), self._H, self._F, self._f)

    def identify(self, z: np.ndarray, theta: np.ndarray) -> tuple[int, ...]:
        """A linearly independent optimal active set at θ from an (accurate) optimiser z.

        Candidates are the rows with slack below a scaled ``ACTIVE_CANDIDATE_SLACK``; non-negative multipliers
        satisfying stationarity are found by NNLS, whose support is a linearly independent set
        (Carathéodory), which is exactly what a critical region needs when LICQ fails at θ.
        """
        candidates, columns, rhs, threshold = _nnls_system(
            self._A, self._b, self._B, self._H, self._f, self._F, kernel_array(z), kernel_array(theta),
            ACTIVE_CANDIDATE_SLACK, ACTIVE_SUPPORT_MULTIPLIER)
        if candidates.size == 0:
            return ()
        multipliers, _ = scipy.optimize.nnls(columns, rhs)
        # Plain lists: numpy's masking, sorting and searching cost ~30 µs on these ~5 entries, as much
        # as the NNLS, and the exploration identifies ~20 000 sets on MPQP1 #28.
        weight = dict(zip(candidates.tolist(), multipliers.tolist(), strict=True))
        active = tuple(i for i, w in weight.items() if w > threshold)  # ascending, as the candidates
        while not self.independent(active):
            # NNLS may keep a dependent column with a tiny weight; dropping the weakest restores LICQ.
            weakest = min(active, key=weight.__getitem__)
            active = tuple(a for a in active if a != weakest)
        return active


@numba.njit(cache=True)
def _nnls_system(A, b, B, H, f, F, z, theta, slack_tol, support_multiplier):
    """The NNLS of :meth:`ActiveSetAlgebra.identify` at (z, θ): the candidate rows, whose slack
    b + Bθ − A z is at most ``slack_tol`` (1 + |b + Bθ| + |A||z|), ascending; their columns A_cᵀ and the
    right-hand side −∇ = −(H z + f + F θ); and the weight above which a candidate is active,
    ``support_multiplier`` max(1, |∇|_∞). Compiled, since numpy's calls cost ~40 µs of a 66 µs
    identification (MPQP1 #61)."""
    m, nz = A.shape
    candidates = np.empty(m, np.int64)
    count = 0
    for i in range(m):
        h = b[i]
        for j in range(theta.size):
            h += B[i, j] * theta[j]
        value = 0.0
        size = 0.0
        for c in range(nz):
            value += A[i, c] * z[c]
            size += abs(A[i, c]) * abs(z[c])
        if h - value <= slack_tol * (1.0 + abs(h) + size):
            candidates[count] = i
            count += 1
    gradient = f.copy()
    for r in range(nz):
        for c in range(nz):
            gradient[r] += H[r, c] * z[c]
        for j in range(theta.size):
            gradient[r] += F[r, j] * theta[j]
    columns = np.empty((nz, count))
    for j in range(count):
        for r in range(nz):
            columns[r, j] = A[candidates[j], r]
    threshold = support_multiplier * max(1.0, np.abs(gradient).max())
    return candidates[:count].copy(), columns, -gradient, threshold


@numba.njit(cache=True)
def kkt_matrix(H: np.ndarray, A: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The KKT matrix [H A_𝒜ᵀ; A_𝒜 0] of the active rows ``rows`` of A."""
    nz, na = H.shape[0], rows.size
    kkt = np.zeros((nz + na, nz + na))
    kkt[:nz, :nz] = H
    for i in range(na):
        for c in range(nz):
            kkt[c, nz + i] = A[rows[i], c]
            kkt[nz + i, c] = A[rows[i], c]
    return kkt


@numba.njit(cache=True)
def _law_arrays(idx, H, f, F, A, B, b):
    """(K, k, L, l, rows_A, rows_b) of :class:`ActiveSetLaw` for the active rows ``idx`` (ascending), each
    flattened and concatenated in that order into one buffer, by one solve of the KKT system of the
    module docstring with nθ + 1 right-hand sides; compiled, since the exploration builds one law per
    region and per failed guess, and numpy's calls on these small matrices cost several times their
    arithmetic."""
    na, nt, nz = idx.size, B.shape[1], H.shape[0]
    size = nz + na
    kkt = kkt_matrix(H, A, idx)
    rhs = np.zeros((size, nt + 1))
    rhs[:nz, :nt] = -F
    rhs[:nz, nt] = -f
    for i in range(na):
        rhs[nz + i, :nt] = B[idx[i]]
        rhs[nz + i, nt] = b[idx[i]]
    X = np.linalg.solve(kkt, rhs)
    packed = np.empty(size * (nt + 1) + b.size * (nt + 1))
    packed[:nz * nt].reshape(nz, nt)[:] = X[:nz, :nt]
    packed[nz * nt:nz * (nt + 1)] = X[:nz, nt]
    packed[nz * (nt + 1):nz * (nt + 1) + na * nt].reshape(na, nt)[:] = X[nz:, :nt]
    packed[nz * (nt + 1) + na * nt:size * (nt + 1)] = X[nz:, nt]
    _write_region_rows(idx, A, B, b, packed)
    return packed


@numba.njit(cache=True)
def _law_from_head(idx, A, B, b, head):
    """:func:`_law_arrays`' buffer from its head (K, k, L, l), without the KKT solve."""
    nt = B.shape[1]
    packed = np.empty(head.size + b.size * (nt + 1))
    packed[:head.size] = head
    _write_region_rows(idx, A, B, b, packed)
    return packed


@numba.njit(cache=True)
def _write_region_rows(idx, A, B, b, packed):
    """The region's rows (rows_A, rows_b) into a law buffer from its K, k and L, l."""
    na, nt, nz = idx.size, B.shape[1], A.shape[1]
    m = b.size
    size = nz + na
    is_active = np.zeros(m, np.bool_)
    is_active[idx] = True
    inactive = np.flatnonzero(~is_active)
    K = packed[:nz * nt].reshape(nz, nt)
    k = packed[nz * nt:nz * (nt + 1)]
    L = packed[nz * (nt + 1):nz * (nt + 1) + na * nt].reshape(na, nt)
    l = packed[nz * (nt + 1) + na * nt:size * (nt + 1)]
    rows_A = packed[size * (nt + 1):size * (nt + 1) + m * nt].reshape(m, nt)
    rows_b = packed[size * (nt + 1) + m * nt:]
    for r in range(inactive.size):
        row = inactive[r]
        for j in range(nt):
            acc = -B[row, j]
            for c in range(nz):
                acc += A[row, c] * K[c, j]
            rows_A[r, j] = acc
        acc = b[row]
        for c in range(nz):
            acc -= A[row, c] * k[c]
        rows_b[r] = acc
    for i in range(na):
        for j in range(nt):
            rows_A[inactive.size + i, j] = -L[i, j]
        rows_b[inactive.size + i] = l[i]


@numba.njit(cache=True)
def _independent_rows(A, idx, tol):
    """Whether the rows ``idx`` of A are linearly independent: σ_min > tol · max(σ_max, 1). Compiled,
    since the exploration asks it for every guessed active set.

    Most sets are far from dependent, and bounds settle them: with A_idx = R Q (Gram–Schmidt, R lower
    triangular, Q orthonormal rows), σ_max ≤ ‖A_idx‖_F and σ_min ≥ 1 / ‖R⁻¹‖_F. When these give
    σ_min > ``LICQ_SCREEN`` · max(‖A_idx‖_F, 1), far above ``tol`` (so Q's loss of orthogonality,
    about 1e-16 / LICQ_SCREEN, cannot matter), the rows are independent; otherwise the SVD decides.
    The SVD alone took ~16 µs, 3 % of the exploration of MPQP1 #2."""
    k, n = idx.size, A.shape[1]
    Q = np.empty((k, n))
    R = np.zeros((k, k))
    frobenius = 0.0
    screened = True
    for r in range(k):
        for c in range(n):
            Q[r, c] = A[idx[r], c]
            frobenius += Q[r, c] * Q[r, c]
        for s in range(r):
            dot = 0.0
            for c in range(n):
                dot += Q[s, c] * Q[r, c]
            R[r, s] = dot
            for c in range(n):
                Q[r, c] -= dot * Q[s, c]
        norm = 0.0
        for c in range(n):
            norm += Q[r, c] * Q[r, c]
        norm = np.sqrt(norm)
        if norm == 0.0:
            screened = False
            break
        R[r, r] = norm
        for c in range(n):
            Q[r, c] /= norm
    if screened:
        # ‖R⁻¹‖_F by forward substitution on the columns of the identity
        inverse = 0.0
        x = np.empty(k)
        for col in range(k):
            for r in range(col, k):
                acc = 1.0 if r == col else 0.0
                for s in range(col, r):
                    acc -= R[r, s] * x[s]
                x[r] = acc / R[r, r]
                inverse += x[r] * x[r]
        if 1.0 / np.sqrt(inverse) > LICQ_SCREEN * max(np.sqrt(frobenius), 1.0):
            return True
    singular = np.linalg.svd(A[idx], full_matrices=False)[1]
    return singular[-1] > tol * max(singular[0], 1.0)


@numba.njit(cache=True)
def _value_functions(K, k, H, F, f):
    """Kernel of :meth:`ActiveSetAlgebra.value_functions`: with z = K θ + k in ½ zᵀH z + fᵀz + zᵀF θ,
    Q_v = Kᵀ H K + Kᵀ F + Fᵀ K, q_v = Kᵀ H k + Kᵀ f + Fᵀ k and c_v = ½ kᵀ H k + fᵀ k. One loop over the
    regions, where numpy's batched products of 5 × 8 matrices cost ~3 µs a region (MPQP1 #28: 0.22 s)."""
    R, nz, nt = K.shape
    Q_v = np.empty((R, nt, nt))
    q_v = np.empty((R, nt))
    c_v = np.empty(R)
    HK = np.empty((nz, nt))
    Hk = np.empty(nz)
    for r in range(R):
        for i in range(nz):
            for t in range(nt):
                acc = 0.0
                for j in range(nz):
                    acc += H[i, j] * K[r, j, t]
                HK[i, t] = acc
            acc = 0.0
            for j in range(nz):
                acc += H[i, j] * k[r, j]
            Hk[i] = acc
        for a in range(nt):
            for b in range(a, nt):
                acc = 0.0
                for i in range(nz):
                    acc += K[r, i, a] * (HK[i, b] + F[i, b]) + F[i, a] * K[r, i, b]
                Q_v[r, a, b] = acc
                Q_v[r, b, a] = acc
            acc = 0.0
            for i in range(nz):
                acc += K[r, i, a] * (Hk[i] + f[i]) + F[i, a] * k[r, i]
            q_v[r, a] = acc
        acc = 0.0
        for i in range(nz):
            acc += k[r, i] * (0.5 * Hk[i] + f[i])
        c_v[r] = acc
    return Q_v, q_v, c_v
