"""H-polytopes {θ : A θ ≤ b}: normalisation, Chebyshev centre, facets and redundancy, by LP (HiGHS)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._lp import linprog
from ._settings import RADIUS_TOL, REDUNDANCY_TOL

#: Upper bound on the Chebyshev radius in the LPs, which keeps them bounded for unbounded sets.
_RADIUS_CAP = 10.0
#: Rows with a smaller norm are constant: 0 ≤ b.
_ZERO_ROW = 1e-12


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

    Of parallel rows with the same normal the tightest is kept.
    """
    order = np.argsort(b, kind="stable")
    keys = np.round(A[order], 12) + 0.0  # + 0.0 folds −0.0 into 0.0, so equal rows hash alike
    first: dict[bytes, int] = {}
    for position, key in zip(order.tolist(), keys, strict=True):
        first.setdefault(key.tobytes(), position)
    return np.array(sorted(first.values()), dtype=int)


def _free(n: int) -> np.ndarray:
    """Lower bounds of (θ, r): θ free, r free."""
    return np.full(n + 1, -np.inf)


def _capped(n: int) -> np.ndarray:
    """Upper bounds of (θ, r): θ free, r ≤ the cap that keeps the LP bounded."""
    return np.r_[np.full(n, np.inf), _RADIUS_CAP]


def chebyshev(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Centre and radius of the largest ball in {θ : A θ ≤ b} (rows of unit norm).

    Returns (None, -inf) when the set is empty. The radius is capped at ``_RADIUS_CAP``.
    """
    n = A.shape[1]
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


def facets_by_duality(A: np.ndarray, b: np.ndarray, center: np.ndarray) -> list[Facet] | None:
    """The facets of a bounded polytope from one convex hull of its polar dual, without LPs.

    With the interior point c, row i reads a_iᵀ(θ − c) ≤ β_i, β_i > 0. Its dual point is a_i / β_i; the
    rows that are facets are exactly the dual points that are vertices of their convex hull, and each
    facet of that hull is a vertex v = c − n/o of the polytope (n, o the hull facet's normal and offset).
    The mean of the vertices on a facet lies in the facet's relative interior.
    Returns None when qhull cannot decide (degenerate input); callers fall back to :func:`facets`.
    """
    from scipy.spatial import ConvexHull, QhullError

    beta = b - A @ center
    if np.any(beta <= 0):
        return None
    dual = A / beta[:, None]
    try:
        hull = ConvexHull(dual)
    except (QhullError, ValueError):
        return None
    offsets = hull.equations[:, -1]
    if np.any(offsets >= 0):
        return None
    vertices = center - hull.equations[:, :-1] / offsets[:, None]
    # Sum, for every dual vertex (row), the primal vertices of the hull facets that contain it.
    n_rows = A.shape[0]
    rows_of = hull.simplices.reshape(-1)
    repeated = np.repeat(vertices, hull.simplices.shape[1], axis=0)
    # bincount per coordinate: an order of magnitude faster than np.add.at for this scatter-add.
    sums = np.stack([np.bincount(rows_of, weights=repeated[:, j], minlength=n_rows)
                     for j in range(A.shape[1])], axis=1)
    counts = np.bincount(rows_of, minlength=n_rows).astype(float)
    found: list[Facet] = []
    for i in hull.vertices:
        point = sums[i] / counts[i]
        slack = b - A @ point
        slack[i] = np.inf
        found.append(Facet(int(i), point, float(slack.min())))
    # qhull decides "vertex of the dual hull" to its own precision; a dual point it calls interior whose
    # row still cuts off a primal vertex is a (small) facet after all, and dropping it would enlarge
    # the region into its neighbours. Such rows are settled by the exact LP test.
    others = np.setdiff1d(np.arange(n_rows), hull.vertices)
    if others.size:
        cutting = others[np.max(vertices @ A[others].T - b[others], axis=0) > REDUNDANCY_TOL]
        if cutting.size:
            found.extend(facets(A, b, cutting))
    return found


def analytic_center(A: np.ndarray, b: np.ndarray, start: np.ndarray, iterations: int = 5) -> np.ndarray:
    """A point near the analytic centre of {θ : Aθ ≤ b}, by damped Newton steps from a strict interior point.

    It only needs to sit well inside the polytope (for the polar-dual hull), not to be the exact centre.
    """
    theta = start.copy()
    for _ in range(iterations):
        slack = b - A @ theta
        inv = 1.0 / slack
        gradient = A.T @ inv
        hessian = (A * (inv * inv)[:, None]).T @ A
        try:
            step = -np.linalg.solve(hessian, gradient)
        except np.linalg.LinAlgError:
            break
        decrease = A @ step
        positive = decrease > 0
        t = 1.0
        if np.any(positive):
            t = min(1.0, 0.9 * float(np.min(slack[positive] / decrease[positive])))
        theta = theta + t * step
        if -gradient @ step < 1e-6:
            break
    return theta
