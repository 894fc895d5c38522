"""H-polytopes {θ : A θ ≤ b}: normalisation, Chebyshev centre, facets and redundancy (compiled; LP: HiGHS)."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ._lp import linprog
from ._settings import (
    FACET_ASCENT_ITERATIONS,
    FACET_ASCENT_ITERATIONS_PER_ROW,
    FACET_BLOCKING,
    FACET_CENTRE_ITERATIONS,
    FACET_DEGENERATE_STEP,
    FACET_DEPENDENT_ROW,
    FACET_MULTIPLIER_SIGN,
    FACET_NEWTON_DAMPING,
    FACET_NEWTON_DECREMENT,
    FACET_PIVOT,
    FACET_RAY_TIE,
    FACET_STATIONARY,
    RADIUS_TOL,
    REDUNDANCY_TOL,
)

#: Upper bound on the Chebyshev radius in the LPs, which keeps them bounded for unbounded sets.
_RADIUS_CAP = 10.0
#: How far the upper bound that the ascent's multipliers give may lie above the Chebyshev radius it
#: reached, for that radius to count as the optimum: far below ``RADIUS_TOL``, which it decides.
_CHEBYSHEV_GAP = 1e-12
#: How far along c the ascent of :func:`support_by_ascent` may go beyond its start: more than any
#: support of a set in the scaled box [−1, 1]^nθ can rise (2 √nθ at most, for a unit normal).
_SUPPORT_CAP = 1e3
#: How far the end of that ascent may violate a row (unit norm) and still decide the support: far
#: below ``RADIUS_TOL``, to which supports are compared.
_SUPPORT_FEASIBILITY = 1e-10
#: Rows with a smaller norm are constant: 0 ≤ b.
_ZERO_ROW = 1e-12
#: Newton steps towards a region's analytic centre.
_CENTRE_ITERATIONS = 5
#: Decimals to which two unit rows must agree to count as one (:func:`unique_rows`).
_UNIQUE_DECIMALS = 12
#: Weights 1 + this·c of coordinate c in the digest that groups possibly equal rows (an irrational step,
#: so that distinct rows rarely share a digest).
_DIGEST_WEIGHT = 0.6180339887498949
#: Slack with which a row still counts as reachable in the box (:func:`region_facets`).
_BOX_REACH_TOL = 1e-12
#: Outcomes of :func:`_region_facets_packed`.
_DECIDED, _INCONSISTENT, _UNDECIDED = 1, 0, -1


def kernel_array(x: np.ndarray) -> np.ndarray:
    """x as a writable C-ordered float64 copy: every array handed to a compiled kernel has this one
    type, so a kernel compiles once, whatever order or flags the problem's arrays carry (a second
    specialisation costs seconds of compilation inside the first solve that meets it)."""
    return np.array(x, dtype=float, order="C")


def normalise(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Rows scaled to unit norm; constant rows (0 ≤ b) removed.

    Returns (A, b, consistent), where ``consistent`` is False when a constant row reads 0 ≤ b < 0.
    """
    norms = np.linalg.norm(A, axis=1)
    constant = norms < _ZERO_ROW
    consistent = bool(np.all(b[constant] >= -REDUNDANCY_TOL))
    keep = ~constant
    return A[keep] / norms[keep, None], b[keep] / norms[keep], consistent


def unique_rows(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Indices of the rows of a normalised system that remain once exact duplicates are dropped.

    Of parallel rows with the same normal (equal to ``_UNIQUE_DECIMALS`` decimals) the tightest is kept,
    the first of equally tight ones.
    """
    b = kernel_array(b)
    return np.flatnonzero(_tightest_of_each_normal(kernel_array(A), b, np.ones(b.size, np.bool_)))


def _free(n: int) -> np.ndarray:
    """Lower bounds of (θ, r): θ free, r free."""
    return np.full(n + 1, -np.inf)


def _capped(n: int) -> np.ndarray:
    """Upper bounds of (θ, r): θ free, r ≤ the cap that keeps the LP bounded."""
    return np.r_[np.full(n, np.inf), _RADIUS_CAP]


def chebyshev(A: np.ndarray, b: np.ndarray, start: np.ndarray | None = None,
              enough: float = np.inf) -> tuple[np.ndarray | None, float]:
    """Centre and radius of the largest ball in {θ : A θ ≤ b} (rows of unit norm), or of any ball of
    radius at least ``enough`` that the ascent reaches (a region's full dimension needs no more: of
    MPQP1 #61's 1014 balls the ascent left to HiGHS, 876 had reached ``RADIUS_TOL``).

    The LP  max r  s.t.  A θ + r 1 ≤ b  is solved by the compiled ascent from θ = ``start`` (default 0;
    any θ is feasible with r its least slack) when its multipliers certify the optimum, where HiGHS
    took ~25x longer and, at its default tolerances, gave radii up to 6e-8 too large for slivers
    (full dimension is decided at ``RADIUS_TOL`` = 1e-7). HiGHS solves the rest. An empty set has a
    negative radius; (None, -inf) when no solver settles the LP. The radius is capped at ``_RADIUS_CAP``.
    """
    A = kernel_array(A)
    b = kernel_array(b)
    n = A.shape[1]
    decided, centre, radius = _chebyshev_from(A, b, np.zeros(n) if start is None else kernel_array(start))
    if decided or radius >= enough:
        return centre, float(radius)
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    x = linprog(cost, np.hstack([A, np.ones((A.shape[0], 1))]), b, _free(n), _capped(n))
    if x is None:
        return None, -np.inf
    return x[:n], float(x[-1])


@dataclass(frozen=True)
class Facet:
    """An (nθ−1)-dimensional face of a polytope: its row index, a relative-interior point and its radius."""

    row: int
    point: np.ndarray
    radius: float


def facets(A: np.ndarray, b: np.ndarray, candidates: np.ndarray | None = None) -> list[Facet]:
    """The facets of {θ : A θ ≤ b} (unit-norm rows, full-dimensional set) among ``candidates``.

    Row i is a facet when the Chebyshev ball of the face {A θ ≤ b, a_iᵀ θ = b_i}, measured within the
    hyperplane, has a radius above ``RADIUS_TOL``; every other row is redundant. The facet's centre is
    the point from which the exploration steps across.
    """
    n = A.shape[1]
    rows = range(A.shape[0]) if candidates is None else candidates
    found: list[Facet] = []
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    for i in rows:
        a_i = A[i]
        # Distance within the hyperplane a_iᵀθ = b_i to the hyperplane of row j is governed by the
        # component of a_j orthogonal to a_i.
        projected = A - np.outer(A @ a_i, a_i)
        widths = np.linalg.norm(projected, axis=1)
        others = np.ones(A.shape[0], dtype=bool)
        others[i] = False
        x = linprog(cost, np.hstack([A[others], widths[others, None]]), b[others], _free(n), _capped(n),
                    A_eq=np.hstack([a_i, 0.0])[None, :], b_eq=np.array([b[i]]))
        if x is not None and x[-1] > RADIUS_TOL:
            found.append(Facet(int(i), x[:n], float(x[-1])))
    return found


def facets_by_ascent(A: np.ndarray, b: np.ndarray, center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The facets of a bounded polytope {θ : A θ ≤ b} (unit-norm rows) with a strict interior point c.

    Returns the facets' row indices (ascending) and one point in the relative interior of each (all
    other rows strict; :func:`facet_centre` moves it inwards).
    Row i is a facet when  max a_iᵀθ  over the other rows exceeds b_i by more than ``REDUNDANCY_TOL``;
    rows are tested in turn and a redundant one leaves the system, so that of two rows on one facet one stays.
    That LP is decided by a primal active-set ascent (compiled, see :func:`_ascend`), which stops as soon
    as row i is cut and starts from whichever earlier LP's optimum (or c) reaches furthest along a_i:
    those optima are feasible for every LP of the polytope. A ray from c along a_i first meets a row
    that is a facet, so those rows need no ascent.
    Rows on which the ascent fails (degenerate or iteration limit) are settled by :func:`facets`.
    """
    beta = b - A @ center
    if np.any(beta <= 0):
        return _as_arrays(facets(A, b), A.shape[1])
    A = np.ascontiguousarray(A, dtype=float)
    rows, points, failed = _facets_of_centred(A, beta, center)
    return _settle_failed(A, b, rows, points, failed)


def _settle_failed(A: np.ndarray, b: np.ndarray, rows: np.ndarray, points: np.ndarray,
                   failed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ascent's facets (``rows``, ``points``) joined by those among the ``failed`` rows, which
    :func:`facets` settles by LP; in ascending row order."""
    if not failed.size:
        return rows, points
    more_rows, more_points = _as_arrays(facets(A, b, failed), A.shape[1])
    order = np.argsort(np.r_[rows, more_rows], kind="stable")
    return np.r_[rows, more_rows][order], np.vstack([points, more_points])[order]


def _as_arrays(found: list[Facet], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices and points of a list of facets."""
    return (np.array([f.row for f in found], dtype=int),
            np.array([f.point for f in found]).reshape(len(found), n))


@numba.njit(cache=True)
def facet_centre(A: np.ndarray, b: np.ndarray, row: int, point: np.ndarray) -> np.ndarray:
    """A point of facet ``row`` of {θ : A θ ≤ b} (its rows all facets) moved from ``point``, in the
    facet's relative interior, towards the facet's analytic centre within its hyperplane: the step
    across the facet starts there, away from the facet's own boundary. Damped Newton steps
    (``FACET_CENTRE_ITERATIONS``) on the barrier of the other rows, with row ``row`` held as an equality.
    Compiled, so that kernels call it too."""
    return _newton_centre(A, b, row, point, FACET_CENTRE_ITERATIONS)


#: What :func:`region_facets` returns: (rows, A_f, b_f, points, centre, radius), or None.
Facets = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float] | None


def region_facets(
    A: np.ndarray, b: np.ndarray, P: np.ndarray, p: np.ndarray, interior: np.ndarray | None,
    inconsistent_tol: float,
) -> Facets:
    """The facets of a critical region {A θ ≤ b} ∩ {P θ ≤ p}, with a point on each and a centre.

    Returns (rows, A_f, b_f, points, centre, radius): ``rows`` indexes the stacked system [A; P] (one
    row of each set of equal normalised rows, the tightest), A_f θ ≤ b_f are the facet rows at unit
    norm, and ``points`` one relative-interior point of each facet. None when a constant row reads
    0 ≤ b < −``inconsistent_tol``, or when the region's Chebyshev radius is below ``RADIUS_TOL``.

    One compiled pass stacks, normalises and deduplicates the rows (as :func:`normalise` then
    :func:`unique_rows`), finds a centre and tests the facets by ascent (:func:`facets_by_ascent`):
    the exploration builds one region per call, where numpy's calls on ~60 × 7 arrays and the calls
    between the kernels cost several times the arithmetic. Rows that the box [−1, 1]^nθ alone implies
    (max a_iᵀs = |a_i|₁ ≤ b_i) are no facets of a region in the box and are not tested. When
    ``interior`` lies farther than ``RADIUS_TOL`` from every row, the centre is a point near the
    analytic centre (damped Newton steps from it: the ascents need a point well inside, not the exact
    centre) and the radius its distance to the nearest row; otherwise the Chebyshev LP decides both,
    from ``interior`` (any point near the region, or None) as its start, stopped at any ball of
    radius ``RADIUS_TOL`` it reaches (:func:`chebyshev`).
    """
    start = np.full(A.shape[1], np.nan) if interior is None else np.asarray(interior, dtype=float)
    A = np.ascontiguousarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    status, facet_rows, packed = _region_facets_packed(A, b, P, p, start, inconsistent_tol)
    if status == _INCONSISTENT:
        return None
    if status == _DECIDED:
        k, n = facet_rows.size, A.shape[1]
        e1 = k * n
        e2 = e1 + k
        e3 = e2 + k * n
        e4 = e3 + n
        return (facet_rows, packed[:e1].reshape(k, n), packed[e1:e2], packed[e2:e3].reshape(k, n),
                packed[e3:e4], float(packed[e4]))
    ok, rows, A_u, b_u, candidates, centre, radius, facet, points, failed = _region_facets(
        A, b, P, p, start, inconsistent_tol)
    if radius == -np.inf:
        centre, radius = chebyshev(A_u, b_u, interior, enough=RADIUS_TOL)
        if centre is None or radius < RADIUS_TOL:
            return None
        facet, points = facets_by_ascent(A_u[candidates], b_u[candidates], centre)
    elif failed.size:
        facet, points = _settle_failed(A_u[candidates], b_u[candidates], facet, points, failed)
    chosen = candidates[facet]
    return rows[chosen], A_u[chosen], b_u[chosen], points, centre, radius


# -- compiled kernels ------------------------------------------------------------------------------


@numba.njit(cache=True)
def max_violation(A: np.ndarray, b: np.ndarray, theta: np.ndarray) -> float:
    """max_i (a_iᵀθ − b_i): ≤ 0 inside {θ : Aθ ≤ b}. Compiled, since the exploration asks it ~30 times
    per region, where numpy's three calls cost 5x more than the arithmetic."""
    worst = -np.inf
    for i in range(b.size):
        acc = -b[i]
        for j in range(theta.size):
            acc += A[i, j] * theta[j]
        worst = max(worst, acc)
    return worst

# Every polytope here is shifted so that its interior point is the origin: {y : A y ≤ β}, β > 0.


@numba.njit(cache=True)
def _add_row(A: np.ndarray, i: int, k: int, Q: np.ndarray, R: np.ndarray) -> bool:
    """Orthonormalise row i of A against Q[:k] into Q[k] (Gram–Schmidt, twice for accuracy).

    R[k, :k + 1] receives its coordinates in that basis; False when it is (numerically) dependent.
    """
    n = A.shape[1]
    v = Q[k]
    for c in range(n):
        v[c] = A[i, c]
    for s in range(k):
        R[k, s] = 0.0
    for _ in range(2):
        for s in range(k):
            dot = 0.0
            for c in range(n):
                dot += Q[s, c] * v[c]
            R[k, s] += dot
            for c in range(n):
                v[c] -= dot * Q[s, c]
    norm = 0.0
    for c in range(n):
        norm += v[c] * v[c]
    norm = np.sqrt(norm)
    if norm < FACET_DEPENDENT_ROW:
        return False
    R[k, k] = norm
    for c in range(n):
        v[c] /= norm
    return True


@numba.njit(cache=True)
def _drop_row(W, k, q, Q, R):
    """Remove W[q] from the working set W[:k], whose rows are R[:k, :k] Q[:k] (R lower triangular, Q
    orthonormal rows), and restore that form for the k − 1 left; returns k − 1.

    The rows after q move up one and each keeps one entry above the diagonal of R, which a Givens
    rotation of columns (r, r + 1) of R, and rows (r, r + 1) of Q, removes: O(k (k + n)), where
    orthonormalising those rows again (as :func:`_add_row`) costs O(k² n) and took most of an ascent's
    time at a vertex (nθ = 8)."""
    for r in range(q, k - 1):
        W[r] = W[r + 1]
        for s in range(r + 2):
            R[r, s] = R[r + 1, s]
    k -= 1
    n = Q.shape[1]
    for r in range(q, k):
        a = R[r, r]
        e = R[r, r + 1]
        rho = np.sqrt(a * a + e * e)
        c = a / rho
        s = e / rho
        for i in range(r, k):
            x = R[i, r]
            z = R[i, r + 1]
            R[i, r] = c * x + s * z
            R[i, r + 1] = c * z - s * x
        for col in range(n):
            x = Q[r, col]
            z = Q[r + 1, col]
            Q[r, col] = c * x + s * z
            Q[r + 1, col] = c * z - s * x
    return k


@numba.njit(cache=True)
def _ascend(A, AT, beta, alive, j, cap, cut_tol, max_iter, y, W, k, Q, R, in_w, Ay, d, Ad, h, lam):
    """Increase a_jᵀy over {A y ≤ β} (the ``alive`` rows) with row j relaxed to β_j + cap, from a feasible y
    with tight rows W[:k], where Q[:k], R[:k, :k] orthonormalise W[:k] and Ay holds A y (as an ascent
    leaves them); when W holds row j, which this LP relaxes, they are recomputed without it. AT is Aᵀ,
    C-ordered.

    The working set W holds linearly independent tight rows; the direction is a_j projected on their
    null space, and at a stationary point the row with the most negative multiplier is dropped (the
    one of least index after a degenerate step, Bland's rule against cycling).
    Returns (status, k): 1 when a_jᵀy > β_j + cut_tol (row j is cut; y is feasible for the others),
    0 at an optimum below that (row j is redundant; y, W[:k] are an optimal vertex or face point),
    negative on failure (−1 iterations, −2 dependent rows, −3 unbounded).
    """
    m, n = A.shape
    kept = 0
    for r in range(k):
        if W[r] != j:  # row j is relaxed in this LP, so it cannot be tight
            W[kept] = W[r]
            kept += 1
    factored = kept == k
    k = kept
    in_w[:] = False
    for r in range(k):
        in_w[W[r]] = True
        if not factored and not _add_row(A, W[r], r, Q, R):
            return -2, k
    if not factored:
        for i in range(m):
            acc = 0.0
            for c in range(n):
                acc += A[i, c] * y[c]
            Ay[i] = acc
    degenerate = False
    for _ in range(max_iter):
        for s in range(k):
            acc = 0.0
            for c in range(n):
                acc += Q[s, c] * A[j, c]
            h[s] = acc
        d_norm2 = 0.0
        if k < n:
            for c in range(n):
                d[c] = A[j, c]
            for s in range(k):
                for c in range(n):
                    d[c] -= h[s] * Q[s, c]
            for c in range(n):
                d_norm2 += d[c] * d[c]
        if d_norm2 <= FACET_STATIONARY * FACET_STATIONARY:
            # a_j = Σ λ_r a_{W[r]}: back-substitute through the triangular R.
            for s in range(k - 1, -1, -1):
                acc = h[s]
                for r in range(s + 1, k):
                    acc -= R[r, s] * lam[r]
                lam[s] = acc / R[s, s]
            q = -1
            if degenerate:
                least = m
                for r in range(k):
                    if lam[r] < -FACET_MULTIPLIER_SIGN and W[r] < least:
                        least = W[r]
                        q = r
            else:
                low = -FACET_MULTIPLIER_SIGN
                for r in range(k):
                    if lam[r] < low:
                        low = lam[r]
                        q = r
            if q == -1:
                return 0, k
            in_w[W[q]] = False
            k = _drop_row(W, k, q, Q, R)
            continue
        d_norm = np.sqrt(d_norm2)
        step = np.inf
        blocking = -1
        # A d column by column from Aᵀ: the loop over rows vectorises, where a dot product per row
        # waited on each of its n additions in turn (the same sums in the same order; MPQP1 #32's
        # facet LPs went 209 → 187 µs a region).
        for i in range(m):
            Ad[i] = 0.0
        for c in range(n):
            dc = d[c]
            for i in range(m):
                Ad[i] += AT[c, i] * dc
        for i in range(m):
            if in_w[i] or not alive[i]:
                continue
            acc = Ad[i]
            if acc <= FACET_BLOCKING * d_norm:
                continue
            bound = beta[i] + cap if i == j else beta[i]
            t = max(bound - Ay[i], 0.0) / acc
            if t < step:
                step = t
                blocking = i
        if blocking < 0:
            return -3, k
        for c in range(n):
            y[c] += step * d[c]
        for i in range(m):
            if alive[i] and not in_w[i]:
                Ay[i] += step * Ad[i]
        degenerate = step * d_norm < FACET_DEGENERATE_STEP
        if Ay[j] > beta[j] + cut_tol:
            return 1, k
        W[k] = blocking
        in_w[blocking] = True
        if not _add_row(A, blocking, k, Q, R):
            return -2, k
        k += 1
    return -1, k


@numba.njit(cache=True)
def _irredundant(A, beta, cut_tol, cap, max_iter):
    """Per row of {A y ≤ β}: status (1 facet, 0 redundant, < 0 undecided) and, for facets, a point on it
    in its relative interior (all other rows strictly satisfied)."""
    m, n = A.shape
    status = np.zeros(m, np.int64)
    points = np.zeros((m, n))
    # The ray y = t a_j first meets row i at t = β_i / a_iᵀa_j; a unique first meeting is a facet point.
    # The products a_iᵀa_j come from one BLAS call: as loops they were a quarter of this function's time.
    gram = A @ A.T
    AT = np.ascontiguousarray(A.T)
    for j in range(m):
        first = np.inf
        hit = -1
        unique = True
        for i in range(m):
            c = gram[i, j]
            if c > FACET_BLOCKING:
                t = beta[i] / c
                if t < first * (1.0 - FACET_RAY_TIE):
                    first = t
                    hit = i
                    unique = True
                elif t <= first * (1.0 + FACET_RAY_TIE):
                    unique = False
        if hit >= 0 and unique and status[hit] == 0:
            status[hit] = 1
            for col in range(n):
                points[hit, col] = first * A[j, col]
    Q = np.zeros((n, n))
    R = np.zeros((n, n))
    in_w = np.zeros(m, np.bool_)
    Ay = np.zeros(m)
    d = np.zeros(n)
    Ad = np.zeros(m)
    h = np.zeros(n)
    lam = np.zeros(n)
    # Optimal points of the redundant rows' LPs (and the centre, y = 0), each with its tight rows, their
    # factors and A y: the LP of row j starts from the one that already goes furthest along a_j, a few
    # pivots from its optimum. They stay feasible, since rows only ever leave the system.
    starts_y = np.zeros((m + 1, n))
    starts_W = np.empty((m + 1, n), np.int64)
    starts_k = np.zeros(m + 1, np.int64)
    starts_Q = np.empty((m + 1, n, n))
    starts_R = np.empty((m + 1, n, n))
    starts_Ay = np.empty((m + 1, m))
    starts_Ay[0] = 0.0
    n_starts = 1
    y = np.zeros(n)
    W = np.empty(n, np.int64)
    # A redundant row leaves the system before the next test: of two rows on one facet, each is
    # redundant given the other, and testing both against all rows would drop the facet. Testing from
    # the last row keeps the first of them (a primal row before a dual or parameter-set row).
    alive = np.ones(m, np.bool_)
    for j in range(m - 1, -1, -1):
        if status[j] == 1:
            continue
        start = 0
        furthest = -np.inf
        for v in range(n_starts):
            reach = 0.0
            for col in range(n):
                reach += A[j, col] * starts_y[v, col]
            if reach > furthest:
                furthest = reach
                start = v
        y[:] = starts_y[start]
        W[:] = starts_W[start]
        Q[:] = starts_Q[start]
        R[:] = starts_R[start]
        Ay[:] = starts_Ay[start]
        s, k = _ascend(A, AT, beta, alive, j, cap, cut_tol, max_iter, y, W, starts_k[start], Q, R, in_w, Ay,
                       d, Ad, h, lam)
        status[j] = s
        alive[j] = s != 0
        if s == 1:
            # Scaling y back onto hyperplane j keeps every other row strict (y = 0 is interior).
            reach = 0.0
            for col in range(n):
                reach += A[j, col] * y[col]
            for col in range(n):
                points[j, col] = y[col] * (beta[j] / reach)
        elif s == 0:
            # An optimum of a redundant row lies in the polytope: a feasible start for the next LP.
            starts_y[n_starts] = y
            starts_W[n_starts] = W
            starts_k[n_starts] = k
            starts_Q[n_starts] = Q
            starts_R[n_starts] = R
            starts_Ay[n_starts] = Ay
            n_starts += 1
    return status, points


@numba.njit(cache=True)
def _chebyshev_from(A, b, start):
    """The Chebyshev LP  max r  s.t.  a_iᵀθ + r ≤ b_i  (unit rows, r ≤ ``_RADIUS_CAP``) by the ascent of
    :func:`_ascend`, from θ = ``start`` with r its least slack (feasible, if negative). Returns
    (decided, centre, radius). It is decided only when the ascent's multipliers certify the optimum:
    λ ≥ 0 on its tight rows with Σ λ_w (a_w, 1) = (0, 1) makes Σ λ_w b_w an upper bound on r, which
    must meet the r reached within ``_CHEBYSHEV_GAP``. On thin slivers the ascent can stop short of
    the optimum (MPQP1 #17: 8.0e-8 where the radius is 1.05e-7), and then HiGHS decides."""
    m, n = A.shape
    scale = 1.0 / np.sqrt(2.0)  # rows (a_i, 1) at unit norm, as the ascent's tolerances expect
    M = np.zeros((m + 1, n + 1))
    beta = np.zeros(m + 1)
    y = np.zeros(n + 1)
    least = np.inf
    for i in range(m):
        slack = b[i]
        for c in range(n):
            M[i, c] = A[i, c] * scale
            slack -= A[i, c] * start[c]
        M[i, n] = scale
        beta[i] = b[i] * scale
        least = min(least, slack)
    M[m, n] = 1.0
    y[:n] = start
    y[n] = least
    Ay = M @ y
    size = n + 1
    W = np.empty(size, np.int64)
    lam = np.zeros(size)
    s, k = _ascend(M, np.ascontiguousarray(M.T), beta, np.ones(m + 1, np.bool_), m, _RADIUS_CAP, np.inf,
                   FACET_ASCENT_ITERATIONS_PER_ROW * (m + 1) + FACET_ASCENT_ITERATIONS, y, W, 0,
                   np.zeros((size, size)), np.zeros((size, size)), np.zeros(m + 1, np.bool_), Ay,
                   np.zeros(size), np.zeros(m + 1), np.zeros(size), lam)
    if s != 0:
        return False, y[:n].copy(), y[n]
    residual = np.zeros(size)
    residual[n] = 1.0
    upper = 0.0
    for r in range(k):
        weight = max(lam[r], 0.0)
        row = W[r]
        upper += weight * (beta[row] + (_RADIUS_CAP if row == m else 0.0))
        for c in range(size):
            residual[c] -= weight * M[row, c]
    gap = upper - y[n] + np.sqrt((residual * residual).sum()) * _RADIUS_CAP
    return gap <= _CHEBYSHEV_GAP * max(1.0, abs(y[n])), y[:n].copy(), y[n]


@numba.njit(cache=True)
def support_by_ascent(G: np.ndarray, g: np.ndarray, c: np.ndarray, start: np.ndarray) -> tuple[bool, float]:
    """max cᵀx  s.t.  G x ≤ g  (unit rows and unit c) by the ascent of :func:`_ascend`, from a feasible
    ``start``: c is the ascent's row, relaxed by ``_SUPPORT_CAP``. Returns (decided, value). It is
    decided when the ascent ends at a point of the polytope (to ``_SUPPORT_FEASIBILITY``) that its
    multipliers certify: λ ≥ 0 on its tight rows G_w, with Σ λ_w G_w = c to ``FACET_STATIONARY``, so
    that no feasible x goes further along c (LP duality); otherwise (the cap reached, or the ascent
    failed) an LP solver must decide."""
    m, n = G.shape
    M = np.empty((m + 1, n))
    M[:m] = G
    M[m] = c
    beta = np.empty(m + 1)
    beta[:m] = g
    y = start.copy()
    beta[m] = c @ y
    Ay = M @ y
    W = np.empty(n, np.int64)
    lam = np.zeros(n)
    in_w = np.zeros(m + 1, np.bool_)
    status, k = _ascend(M, np.ascontiguousarray(M.T), beta, np.ones(m + 1, np.bool_), m, _SUPPORT_CAP,
                        np.inf, FACET_ASCENT_ITERATIONS_PER_ROW * (m + 1) + FACET_ASCENT_ITERATIONS, y, W, 0,
                        np.zeros((n, n)), np.zeros((n, n)), in_w, Ay, np.zeros(n), np.zeros(m + 1),
                        np.zeros(n), lam)
    if status != 0 or in_w[m]:
        return False, np.nan
    residual = c.copy()
    for r in range(k):
        if lam[r] < -FACET_MULTIPLIER_SIGN:
            return False, np.nan
        for col in range(n):
            residual[col] -= lam[r] * M[W[r], col]
    if np.sqrt((residual * residual).sum()) > FACET_STATIONARY:
        return False, np.nan
    # A start off the polytope (the optimiser at a point just outside a region, through rows of norm
    # 10⁴: MPQP1 #7) can leave the end off it, where cᵀx may exceed the support.
    for i in range(m):
        if Ay[i] > beta[i] + _SUPPORT_FEASIBILITY:
            return False, np.nan
    return True, c @ y


@numba.njit(cache=True)
def solve_dense(M: np.ndarray, r: np.ndarray) -> tuple[bool, np.ndarray]:
    """M x = r by Gaussian elimination with partial pivoting; False when a pivot is negligible."""
    x = r.copy()
    return _solve_in_place(M.copy(), x.reshape(x.size, 1)), x


@numba.njit(cache=True)
def solve_columns(M: np.ndarray, R: np.ndarray) -> tuple[bool, np.ndarray]:
    """M X = R for every column of R, with one elimination of M: each column gets the numbers that
    :func:`solve_dense` gives it alone."""
    X = R.copy()
    return _solve_in_place(M.copy(), X), X


@numba.njit(cache=True)
def _solve_in_place(M, X):
    """:func:`solve_columns` overwriting M (with its elimination) and X (from R to the solution)."""
    n, columns = X.shape
    big = 0.0
    for i in range(n):
        for k in range(n):
            big = max(big, abs(M[i, k]))
    for c in range(n):
        p = c
        for i in range(c + 1, n):
            if abs(M[i, c]) > abs(M[p, c]):
                p = i
        if abs(M[p, c]) <= FACET_PIVOT * big:
            return False
        if p != c:
            for k in range(n):
                M[c, k], M[p, k] = M[p, k], M[c, k]
            for j in range(columns):
                X[c, j], X[p, j] = X[p, j], X[c, j]
        for i in range(c + 1, n):
            f = M[i, c] / M[c, c]
            if f != 0.0:
                for k in range(c, n):
                    M[i, k] -= f * M[c, k]
                for j in range(columns):
                    X[i, j] -= f * X[c, j]
    for j in range(columns):
        for c in range(n - 1, -1, -1):
            acc = X[c, j]
            for k in range(c + 1, n):
                acc -= M[c, k] * X[k, j]
            X[c, j] = acc / M[c, c]
    return True


@numba.njit(cache=True)
def _newton_centre(A, beta, on, y, iterations):
    """Damped Newton steps for  min −Σ log(β_i − a_iᵀy)  over the rows of A (row ``on`` excluded and held
    as the equality a_onᵀy = β_on when on ≥ 0), from a point y strictly inside the other rows."""
    m, n = A.shape
    size = n + 1 if on >= 0 else n
    y = y.copy()
    K = np.empty((size, size))
    rhs = np.empty(size)
    solution = np.empty(size)
    slacks = np.empty(m)
    # The Hessian Σ a_i a_iᵀ / s_i² as BᵀB with B's rows a_i / s_i, held by column so that each entry
    # is one dot product accumulated in a register.
    B = np.zeros((n, m))
    for _ in range(iterations):
        for i in range(m):
            if i == on:
                continue
            slack = beta[i]
            for c in range(n):
                slack -= A[i, c] * y[c]
            if slack <= 0.0:
                return y
            slacks[i] = slack
            inv = 1.0 / slack
            for c in range(n):
                B[c, i] = inv * A[i, c]
        for c in range(n):
            acc = 0.0
            for i in range(m):
                acc -= B[c, i]
            rhs[c] = acc
            for e in range(c + 1):
                acc = 0.0
                for i in range(m):
                    acc += B[c, i] * B[e, i]
                K[c, e] = acc
                K[e, c] = acc
        if on >= 0:
            for c in range(n):
                K[c, n] = A[on, c]
                K[n, c] = A[on, c]
            K[n, n] = 0.0
            rhs[n] = 0.0
        solution[:] = rhs
        if not _solve_in_place(K, solution.reshape(size, 1)):
            return y
        decrease = 0.0
        reach = 1.0
        for i in range(m):
            if i == on:
                continue
            rate = 0.0
            for c in range(n):
                rate += A[i, c] * solution[c]
            if rate > 0.0:
                reach = min(reach, FACET_NEWTON_DAMPING * slacks[i] / rate)
        for c in range(n):
            decrease += rhs[c] * solution[c]
            y[c] += reach * solution[c]
        if decrease < FACET_NEWTON_DECREMENT:
            break
    return y


@numba.njit(cache=True)
def _region_rows(A, b, P, p, start, inconsistent_tol):
    """Stacked, normalised, deduplicated rows of :func:`region_facets`, which rows the box reaches, and a
    centre and radius (−inf: none) from ``start`` (all NaN when there is no interior point)."""
    m_law, n = A.shape
    m = m_law + P.shape[0]
    stacked = np.empty((m, n))
    bound = np.empty(m)
    stacked[:m_law] = A
    stacked[m_law:] = P
    bound[:m_law] = b
    bound[m_law:] = p
    live = np.zeros(m, np.bool_)
    for i in range(m):
        norm = 0.0
        for c in range(n):
            norm += stacked[i, c] * stacked[i, c]
        norm = np.sqrt(norm)
        if norm < _ZERO_ROW:
            if bound[i] < -inconsistent_tol:
                return False, np.empty(0, np.int64), stacked[:0], bound[:0], live[:0], start, -np.inf
            continue
        live[i] = True
        for c in range(n):
            stacked[i, c] /= norm
        bound[i] /= norm
    keep = _tightest_of_each_normal(stacked, bound, live)
    rows = np.flatnonzero(keep)
    A_u = stacked[rows]
    b_u = bound[rows]
    reach = np.abs(A_u).sum(axis=1) > b_u - _BOX_REACH_TOL
    if np.isnan(start[0]):
        return True, rows, A_u, b_u, reach, start, -np.inf
    beta = b_u - A_u @ start
    if beta.min() <= RADIUS_TOL:
        return True, rows, A_u, b_u, reach, start, -np.inf
    centre = start + _newton_centre(A_u, beta, -1, np.zeros(n), _CENTRE_ITERATIONS)
    return True, rows, A_u, b_u, reach, centre, (b_u - A_u @ centre).min()


@numba.njit(cache=True)
def _facets_of_centred(A, beta, centre):
    """Kernel of :func:`facets_by_ascent` on {A y ≤ β}, y = θ − centre, β > 0: the facet rows, a point
    on each (in θ) and the rows the ascent left undecided."""
    status, points = _irredundant(A, beta, REDUNDANCY_TOL, _RADIUS_CAP,
                                  FACET_ASCENT_ITERATIONS_PER_ROW * A.shape[0] + FACET_ASCENT_ITERATIONS)
    rows = np.flatnonzero(status == 1)
    found = np.empty((rows.size, A.shape[1]))
    for r in range(rows.size):
        for c in range(A.shape[1]):
            found[r, c] = points[rows[r], c] + centre[c]
    return rows, found, np.flatnonzero(status < 0)


@numba.njit(cache=True)
def _region_facets(A, b, P, p, start, inconsistent_tol):
    """Kernel of :func:`region_facets`: the deduplicated rows, the candidates (indices into them), the
    centre and radius (−inf: none found), and over the candidates the facets, their points and the
    undecided rows (all of them when the centre is not strictly inside every candidate)."""
    ok, rows, A_u, b_u, reach, centre, radius = _region_rows(A, b, P, p, start, inconsistent_tol)
    candidates = np.flatnonzero(reach | (rows >= A.shape[0]))
    none = np.empty(0, np.int64)
    if not ok or radius == -np.inf or candidates.size == 0:
        return ok, rows, A_u, b_u, candidates, centre, radius, none, np.empty((0, A.shape[1])), none
    A_c = A_u[candidates]
    beta = b_u[candidates] - A_c @ centre
    if beta.min() <= 0.0:
        return (ok, rows, A_u, b_u, candidates, centre, radius, none, np.empty((0, A.shape[1])),
                np.arange(candidates.size))
    facet, points, failed = _facets_of_centred(A_c, beta, centre)
    return ok, rows, A_u, b_u, candidates, centre, radius, facet, points, failed


@numba.njit(cache=True)
def _region_facets_packed(A, b, P, p, start, inconsistent_tol):
    """:func:`_region_facets` with a final answer packed for :func:`region_facets`: (``_DECIDED``, the
    facet rows of [A; P], [A_f | b_f | points | centre | radius] flattened), or ``_INCONSISTENT``, or
    ``_UNDECIDED`` when an LP must settle the centre or some rows (then region_facets asks
    _region_facets for its parts). Each array a kernel returns costs ~1 µs to hand back, more than
    the packing."""
    ok, rows, A_u, b_u, candidates, centre, radius, facet, points, failed = _region_facets(
        A, b, P, p, start, inconsistent_tol)
    none = np.empty(0, np.int64)
    if not ok:
        return _INCONSISTENT, none, np.empty(0)
    if radius == -np.inf or failed.size:
        return _UNDECIDED, none, np.empty(0)
    chosen = candidates[facet]
    k, n = chosen.size, A.shape[1]
    packed = np.empty(2 * k * n + k + n + 1)
    for r in range(k):
        for c in range(n):
            packed[r * n + c] = A_u[chosen[r], c]
            packed[k * n + k + r * n + c] = points[r, c]
        packed[k * n + r] = b_u[chosen[r]]
    for c in range(n):
        packed[2 * k * n + k + c] = centre[c]
    packed[2 * k * n + k + n] = radius
    return _DECIDED, rows[chosen], packed


@numba.njit(cache=True)
def _tightest_of_each_normal(A, b, live):
    """Kernel of :func:`unique_rows` over the ``live`` rows: whether each row stays (dead rows do not)."""
    m, n = A.shape
    rounded = np.empty((m, n))
    # Equal rounded rows have equal weighted sums, so only rows of equal sums need comparing.
    digest = np.empty(m)
    for i in range(m):
        total = 0.0
        for c in range(n):
            rounded[i, c] = round(A[i, c], _UNIQUE_DECIMALS)
            total += rounded[i, c] * (1.0 + _DIGEST_WEIGHT * c)
        digest[i] = total if live[i] else np.inf
    order = np.argsort(digest)
    keep = live.copy()
    run = 0
    while run < m and live[order[run]]:
        run_end = run + 1
        while run_end < m and digest[order[run_end]] == digest[order[run]]:
            run_end += 1
        for u in range(run, run_end):
            i = order[u]
            for v in range(run, run_end):
                j = order[v]
                if j == i or not (b[j] < b[i] or (b[j] == b[i] and j < i)):
                    continue
                same = True
                for c in range(n):
                    if rounded[i, c] != rounded[j, c]:
                        same = False
                        break
                if same:
                    keep[i] = False
                    break
        run = run_end
    return keep
