"""Exact mp-QP solution by exploring the critical regions across their facets.

The exploration works in the scaled parameter s ∈ [−1, 1]^nθ (``MPQP.scaled``). It starts from a
point of the feasible parameter set, takes the optimal active set there, and builds its critical
region (``active_set``). From the centre of every facet it steps a little across: the region on the
other side is found combinatorially first (the active set plus or minus the constraint that defines
the facet, exact under LICQ and strict complementarity), and otherwise by solving the QP at the
stepped point and reading off a linearly independent optimal active set (``ActiveSetAlgebra.identify``),
which handles LICQ failures and weakly active constraints. A step that lands outside the parameter
set, or where the QP is infeasible, marks a facet of the feasible set 𝓕. A final sampling pass seeds
the exploration again from any feasible point not yet covered, so the partition has no holes.
"""

from __future__ import annotations

import bisect
import contextlib
import gc
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numba
import numpy as np

from . import polytope
from ._lp import FixedPolytopeLP, linprog
from ._settings import (
    EXCHANGE_COEFFICIENT,
    FACET_STEP,
    MEMBERSHIP_TOL,
    PREFETCH_AFTER_REGIONS,
    RADIUS_TOL,
    SolverSettings,
)
from .active_index import WORD_BITS, ActiveSetIndex, insert, lookup, mask_of, words_for
from .active_set import ActiveSetAlgebra, ActiveSetLaw
from .dual_qp import INFEASIBLE, OPTIMAL, DualActiveSetQP, DualResult
from .errors import InfeasibleProblemError, InvalidProblemError, RegionLimitExceeded, TimeLimitExceeded
from .law import ExplicitLaw
from .online import PointSolver
from .prefetch import NOT_BUILT, RegionPrefetch, facets_from_starts
from .problem import MPQP
from .region import RegionTable

#: Progress callback: (regions found, facets still queued).
ProgressCallback = Callable[[int, int], None]

#: Steps tried across a facet, in scaled units, shrinking until the neighbour touches the facet.
_STEPS = (FACET_STEP, FACET_STEP / 10, FACET_STEP / 100, FACET_STEP / 1000)
#: ``_STEPS`` as an array, for kernels.
_STEP_ARRAY = np.array(_STEPS)
#: A neighbour "touches" the facet when the facet point violates none of its rows by more than this.
_TOUCH_TOL = 1e-8
#: Steps across a facet from the facet's own point into a known neighbour (:func:`_plan_crossings`):
#: a neighbour thinner there than the first step is still entered by the next, as from the centre. Not
#: the last, MEMBERSHIP_TOL long: a region across another facet that passes within it of the facet's
#: point would hold that step too, and the facet's point, unlike its centre, can lie that near one.
_KNOWN_STEPS = np.array(_STEPS[:-1])
#: Random points per parameter dimension in the final coverage pass.
_COVERAGE_SAMPLES_PER_DIM = 400
#: Row × sample entries tested at once in the coverage pass: bounds its memory, and small enough that
#: the samples a group covers leave the test of the next.
_COVER_BLOCK_ENTRIES = 500_000
#: How far (scaled units) a recorded boundary facet of 𝓕 may lie inside 𝓕's support and still be one.
_SUPPORT_SLACK = 1e3 * MEMBERSHIP_TOL
#: Decimals of a unit normal a in the key of its support value h(a) = max aᵀs over 𝓕 (a normal off by
#: 1e-9 moves h by at most 1e-9 ‖s‖₁ ≤ 1e-9 nθ in the box, far below RADIUS_TOL).
_NORMAL_DECIMALS = 9
#: How far (scaled units) a region found from a point may miss it and still be taken for the region
#: there, when none holds it to ``MEMBERSHIP_TOL`` (``_Explorer._region_at``).
_NEAR_MISS_TOL = 1e3 * RADIUS_TOL
#: What ``_region_at`` answers for a point where the QP has no feasible z.
_INFEASIBLE = -1
#: Perturbed tries from a point whose identified active set gives a lower-dimensional region.
_PERTURB_TRIES = 5
#: Decimals to which two regions' rows must agree to lie on one facet hyperplane. The two compute it
#: from different laws, equal to far more digits than this.
_PLANE_DECIMALS = 6
#: Significant decimals of an affine law's index key (relative to its largest coefficient).
_LAW_DECIMALS = 9


def _law_key(law: ActiveSetLaw) -> bytes:
    """A hash key of the optimiser z = Kθ + k, to ``_LAW_DECIMALS`` significant digits of its largest
    coefficient."""
    return _rounded_law(law.K, law.k).tobytes()


@numba.njit(cache=True)
def _rounded_law(K: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(K, k) flattened, divided by its largest magnitude and rounded (compiled: one call per region)."""
    coefficients = np.concatenate((K.ravel(), k))
    scale = max(np.abs(coefficients).max(), 1e-300)
    for i in range(coefficients.size):
        coefficients[i] = round(coefficients[i] / scale, _LAW_DECIMALS) + 0.0  # + 0.0 folds −0.0 into 0.0
    return coefficients


class _RowStore:
    """The rows of every region found so far, region after region, in buffers that grow geometrically
    (amortised O(1) append); region r's rows end (exclusive) at ``ends[r]``. With each row, a point
    of its facet and whether the facet's crossing is settled already (it leads back into a known
    region), and the row's origin (:func:`_row_origins_of`), which the compiled kernels read and set
    for a region's facets at once."""

    def __init__(self, ntheta: int) -> None:
        self._A = np.empty((256, ntheta))
        self._b = np.empty(256)
        self._points = np.empty((256, ntheta))
        self._crossed = np.empty(256, dtype=np.bool_)
        self._kinds = np.empty(256, dtype=np.int64)
        self._indices = np.empty(256, dtype=np.int64)
        self._ends = np.empty(64, dtype=np.int64)
        self._size = 0
        self._regions = 0

    def append(self, A: np.ndarray, b: np.ndarray, points: np.ndarray, active: np.ndarray, m: int,
               rows: np.ndarray) -> int:
        """Append a region's rows, facet points (its crossings unsettled) and the rows' origins, which
        :func:`_row_origins_of` finds from ``rows`` (their indices in the region's stacked system), its
        active set and m; its first row's offset. One compiled call: the eight copies into the buffers
        and the origins, each a numpy call, cost ~25 µs a region."""
        offset = self._size
        end = offset + b.size
        if end > self._b.size:
            capacity = max(2 * self._b.size, end)
            self._A = _grown(self._A, capacity, offset)
            self._b = _grown(self._b, capacity, offset)
            self._points = _grown(self._points, capacity, offset)
            self._crossed = _grown(self._crossed, capacity, offset)
            self._kinds = _grown(self._kinds, capacity, offset)
            self._indices = _grown(self._indices, capacity, offset)
        if self._regions == self._ends.size:
            self._ends = _grown(self._ends, 2 * self._ends.size, self._regions)
        _write_rows(self._A, self._b, self._points, self._crossed, self._kinds, self._indices, self._ends,
                    offset, self._regions, A, b, points, active, m, rows)
        self._size = end
        self._regions += 1
        return offset

    def origins_at(self, offset: int, count: int) -> tuple[list[int], list[int]]:
        """(kinds, indices) of the ``count`` rows from ``offset``, as lists."""
        return self._kinds[offset:offset + count].tolist(), self._indices[offset:offset + count].tolist()

    def view(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._A[:self._size], self._b[:self._size], self._ends[:self._regions]

    def buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, b, ends, points, crossed) whole, for kernels that read only the rows of regions already
        appended (slicing them to :meth:`view`'s sizes costs more than such a kernel's arithmetic)."""
        return self._A, self._b, self._ends, self._points, self._crossed

    def origins(self) -> tuple[np.ndarray, np.ndarray]:
        """(kinds, indices) of every row, whole, as :meth:`buffers`."""
        return self._kinds, self._indices

    def first_containing(self, s: np.ndarray, tol: float, loose: float | None = None) -> int | None:
        """The first region (in the order found) whose rows s violates by at most ``tol``; else, given
        ``loose`` (≥ tol), the first that s violates by at most that; else None. One pass for both."""
        A, b, ends = self.view()
        found = _first_containing(A, b, ends, s, tol, tol if loose is None else loose)
        return None if found < 0 else int(found)


class _LawStore:
    """The active set, optimiser z = K s + k, multipliers λ = L s + l, centre and radius of every region
    found so far, stacked as each region is built (geometric growth, as :class:`_RowStore`): gathering
    them from the regions' own arrays after the exploration cost ~9 µs a region, a cache miss for each
    array (0.76 s of MPQP1 #28's 81 480 regions); appended as each region is built, they are still in
    cache (with the RegionTable, #28's rewrite into θ went 1.6 → 0.36 s)."""

    def __init__(self, nz: int, ntheta: int, m: int) -> None:
        self.active_sets: list[tuple[int, ...]] = []
        self._masks = np.empty((64, words_for(m)), np.int64)  # the active sets as bit masks
        self._K = np.empty((64, nz, ntheta))
        self._k = np.empty((64, nz))
        self._centres = np.empty((64, ntheta))
        self._radii = np.empty(64)
        self._L = np.empty((64, ntheta))
        self._l = np.empty(64)
        self._multipliers = 0

    def append(self, law: ActiveSetLaw, active: np.ndarray, centre: np.ndarray, radius: float) -> int:
        """Append a region's law (its active set also as the array ``active``), centre and radius; the
        offset of its multipliers' rows. The copies are one compiled call (as numpy calls, ~15 µs)."""
        regions = len(self.active_sets)
        if regions == self._radii.size:
            capacity = 2 * regions
            self._K = _grown(self._K, capacity, regions)
            self._k = _grown(self._k, capacity, regions)
            self._centres = _grown(self._centres, capacity, regions)
            self._radii = _grown(self._radii, capacity, regions)
            self._masks = _grown(self._masks, capacity, regions)
        start = self._multipliers
        end = start + active.size
        if end > self._l.size:
            capacity = max(2 * self._l.size, end)
            self._L = _grown(self._L, capacity, start)
            self._l = _grown(self._l, capacity, start)
        _write_law(self._K, self._k, self._centres, self._radii, self._masks, self._L, self._l, regions,
                   start, law.K, law.k, law.L, law.l, active, centre, radius)
        self._multipliers = end
        self.active_sets.append(law.active)
        return start

    def optimiser(self, region: int, s: np.ndarray) -> np.ndarray:
        """z = K s + k of region ``region`` at s."""
        return self._K[region] @ s + self._k[region]

    def multipliers(self, offset: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """(L, l) of the ``count`` multipliers from ``offset`` (views, valid until the next append)."""
        return self._L[offset:offset + count], self._l[offset:offset + count]

    def masks(self) -> np.ndarray:
        """The active set of every region as a bit mask (the buffer whole, as ``_RowStore.buffers``)."""
        return self._masks

    def view(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(K, k, L, l, centres, radii) of the regions appended so far."""
        regions, multipliers = len(self.active_sets), self._multipliers
        return (self._K[:regions], self._k[:regions], self._L[:multipliers], self._l[:multipliers],
                self._centres[:regions], self._radii[:regions])


def _grown(buffer: np.ndarray, capacity: int, used: int) -> np.ndarray:
    """A buffer of ``capacity`` rows holding the first ``used`` rows of ``buffer`` (np.resize copied all
    of it twice, filling the new rows with repeats: ~1 % of MPQP1 #28's exploration at 1.8·10⁶ rows)."""
    grown = np.empty((capacity,) + buffer.shape[1:], dtype=buffer.dtype)
    grown[:used] = buffer[:used]
    return grown


@numba.njit(cache=True)
def _write_rows(A_buf, b_buf, points_buf, crossed_buf, kinds_buf, indices_buf, ends, offset, region, A, b,
                points, active, m, rows):
    """Kernel of :meth:`_RowStore.append`: region ``region``'s rows from ``offset``."""
    kinds, indices = _row_origins_of(active, m, rows)
    for q in range(b.size):
        at = offset + q
        for c in range(A.shape[1]):
            A_buf[at, c] = A[q, c]
            points_buf[at, c] = points[q, c]
        b_buf[at] = b[q]
        crossed_buf[at] = False
        kinds_buf[at] = kinds[q]
        indices_buf[at] = indices[q]
    ends[region] = offset + b.size


@numba.njit(cache=True)
def _write_law(K_buf, k_buf, centres, radii, masks, L_buf, l_buf, region, start, K, k, L, l, active, centre,
               radius):
    """Kernel of :meth:`_LawStore.append`: region ``region``'s law, its multipliers' rows from ``start``."""
    K_buf[region] = K
    k_buf[region] = k
    centres[region] = centre
    radii[region] = radius
    masks[region] = mask_of(active, masks.shape[1])
    L_buf[start:start + active.size] = L
    l_buf[start:start + active.size] = l


@numba.njit(cache=True)
def _first_containing(A: np.ndarray, b: np.ndarray, ends: np.ndarray, s: np.ndarray, tol: float,
                      loose: float) -> int:
    """Kernel of :meth:`_RowStore.first_containing` (−1 for none). A region is left at its first row
    violated by more than ``loose``, for most regions one of its first, where a product with every row
    of every region had taken 10 % of MPQP1 #24's exploration at 10⁵ regions."""
    start = 0
    first_loose = -1
    for r in range(ends.size):
        worst = -np.inf
        for i in range(start, ends[r]):
            acc = -b[i]
            for c in range(s.size):
                acc += A[i, c] * s[c]
            worst = max(worst, acc)
            if acc > loose:
                break
        if worst <= tol:
            return r
        if worst <= loose and first_loose < 0:
            first_loose = r
        start = ends[r]
    return first_loose


@numba.njit(cache=True)
def _leaving_rows(G, active, rows, entering, L, l, points, coefficient_tol):
    """For each facet ``rows[q]`` of a region, whose constraint i = ``entering[q]`` becomes active at the
    facet's point θ = ``points[rows[q]]``: the row j of the active set 𝒜 that leaves, or −1 when none
    can. With G = A H⁻¹ Aᵀ, adding row i with multiplier μ ≥ 0 keeps z on the rows of 𝒜 when
    λ'_𝒜 = λ_𝒜(θ) − μ c, c = G_𝒜𝒜⁻¹ G_𝒜i (for a full 𝒜 simply a_i = Σ_k c_k a_k), so the first
    multiplier to reach zero as μ grows is j = argmin over c_k > ``coefficient_tol`` of λ_k(θ) / c_k,
    with λ(θ) = L θ + l: the ratio test of an active-set exchange. One elimination of G_𝒜𝒜 serves all
    the facets of the region."""
    n = active.size
    leaving = np.full(rows.size, -1, np.int64)
    M = np.empty((n, n))
    rhs = np.empty((n, rows.size))
    for r in range(n):
        for k in range(n):
            M[r, k] = G[active[r], active[k]]
        for q in range(rows.size):
            rhs[r, q] = G[active[r], entering[q]]
    solved, c = polytope.solve_columns(M, rhs)
    if not solved:
        return leaving
    for q in range(rows.size):
        theta = points[rows[q]]
        best = np.inf
        for k in range(n):
            if c[k, q] > coefficient_tol:
                lam = l[k]
                for t in range(theta.size):
                    lam += L[k, t] * theta[t]
                if lam / c[k, q] < best:
                    best = lam / c[k, q]
                    leaving[q] = active[k]
    return leaving


@numba.njit(cache=True)
def _settled_at_facets(A, b, ends, points, crossed, number, known, stands, rows, P, p, steps, touch_tol,
                       membership_tol):
    """For each facet ``rows[q]`` of region ``number`` of the store (A, b, ends, points, crossed) with a
    known neighbour ``known[q]`` (−1 for none): whether the neighbour holds the facet's point within
    ``touch_tol`` and a step across it, s = point + step a_row for the first of ``steps`` at which s
    lies in the parameter set {P s ≤ p} and in the neighbour (both within ``membership_tol``). Where
    it does and the answer ``stands[q]`` (does not change as regions are added), the neighbour's
    facets back into region ``number`` are marked crossed (:func:`_mark_way_back`)."""
    settled = np.zeros(rows.size, np.bool_)
    here = 0 if number == 0 else ends[number - 1]
    s = np.empty(A.shape[1])
    for q in range(rows.size):
        r = known[q]
        if r < 0:
            continue
        row = here + rows[q]
        start = 0 if r == 0 else ends[r - 1]
        A_r = A[start:ends[r]]
        b_r = b[start:ends[r]]
        if polytope.max_violation(A_r, b_r, points[row]) > touch_tol:
            continue
        for step in steps:
            for c in range(s.size):
                s[c] = points[row, c] + step * A[row, c]
            if (polytope.max_violation(P, p, s) <= membership_tol
                    and polytope.max_violation(A_r, b_r, s) <= membership_tol):
                settled[q] = True
                break
        if settled[q] and stands[q]:
            _mark_way_back(A, b, ends, points, crossed, r, number, rows[q], touch_tol)
    return settled


@numba.njit(cache=True)
def _plan_crossings(A, b, ends, points, crossed, kinds, indices, masks, number, active, known_keys,
                    known_values, closed_keys, closed_values, nz, G, L, l, P, p, steps, touch_tol,
                    membership_tol, coefficient_tol, rows):
    """The crossings of facets ``rows`` (of region ``number`` of the row store, none a row of the
    parameter set) into regions already known, planned without leaving compiled code. Returns the rows
    of (rows, neighbour, tested, leaving, sliver); per facet:

    - the known region that settles the crossing at the facet's own point (found with the facets),
      without centring it, or −1: one that holds both that point (to ``touch_tol``) and a step across
      it (``steps``), as the crossing from the facet's centre settles it;
    - the region tested (−1: none), and the constraint j that leaves when the region tested is the
      exchange 𝒜 ∪ {i} ∖ {j} (−1: it is the guess). The answer changes with the regions added only
      when the guess, or that exchange, finds another region;
    - whether (1) or not (0) a settled crossing found another region than the combinatorial
      neighbour, which may then be a sliver to build: it was not built or found to fail LICQ
      (``closed_*``) and has at most n_z = ``nz`` constraints.

    The region tested is the combinatorial neighbour (𝒜 with the facet's constraint i added or
    removed), or, when i enters and 𝒜 ∪ {i} is not known, the exchange that :func:`_leaving_rows`
    predicts. About half the crossings of MPQP1 #37 (97 541 of 198 681) are exchanges into a full
    active set (|𝒜| = n_z, so 𝒜 ∪ {i} fails LICQ); of #62, 23 512 are exchanges into smaller ones,
    12 895 of them where a_i is a combination of 𝒜's rows. Where the region tested settles the crossing
    and is no exchange, its facets back into region ``number`` are marked crossed."""
    here = 0 if number == 0 else ends[number - 1]
    count = rows.size
    words = masks.shape[1]
    guesses = np.empty((count, words), np.int64)
    tested = np.empty(count, np.int64)
    leaving = np.full(count, -1, np.int64)
    entering = np.empty(count, np.int64)
    n_entering = 0
    for q in range(count):
        r = here + rows[q]
        i = indices[r]
        guesses[q] = masks[number]
        bit = np.int64(1) << (i % WORD_BITS)
        if kinds[r] == 0:
            guesses[q, i // WORD_BITS] |= bit
        else:
            guesses[q, i // WORD_BITS] &= ~bit
        tested[q] = lookup(known_keys, known_values, guesses[q])
        if tested[q] < 0 and kinds[r] == 0:
            entering[n_entering] = q
            n_entering += 1
    if n_entering and active.size:
        chosen = entering[:n_entering]
        predicted = _leaving_rows(G, active, rows[chosen], indices[here + rows[chosen]], L, l,
                                  points[here:ends[number]], coefficient_tol)
        exchange = np.empty(words, np.int64)
        for e in range(n_entering):
            j = predicted[e]
            if j >= 0:
                q = chosen[e]
                leaving[q] = j
                exchange[:] = guesses[q]
                exchange[j // WORD_BITS] &= ~(np.int64(1) << (j % WORD_BITS))
                tested[q] = lookup(known_keys, known_values, exchange)
    settled = _settled_at_facets(A, b, ends, points, crossed, number, tested, (tested >= 0) & (leaving < 0),
                                 rows, P, p, steps, touch_tol, membership_tol)
    plan = np.zeros((5, count), np.int64)  # one array: each array returned costs ~1 µs to hand back
    plan[0] = rows
    plan[2] = tested
    plan[3] = leaving
    for q in range(count):
        r = tested[q] if settled[q] else -1
        plan[1, q] = r
        if r < 0 or active.size + (1 if kinds[here + rows[q]] == 0 else -1) > nz:
            continue
        differs = False
        for w in range(words):
            differs = differs or masks[r, w] != guesses[q, w]
        plan[4, q] = differs and lookup(closed_keys, closed_values, guesses[q]) < 0
    return plan


@numba.njit(cache=True)
def _plan_region(A, b, ends, points, crossed, kinds, indices, masks, number, active, known_keys,
                 known_values, closed_keys, closed_values, nz, G, L, l, P, p, steps, touch_tol,
                 membership_tol, coefficient_tol, offset):
    """:func:`_plan_crossings` of every facet of region ``number`` (whose rows start at ``offset``) not
    marked crossed and not a row of the parameter set, in row order; those rows come first."""
    end = ends[number]
    rows = np.empty(end - offset, np.int64)
    count = 0
    for r in range(offset, end):
        if not crossed[r] and kinds[r] != 2:
            rows[count] = r - offset
            count += 1
    return _plan_crossings(A, b, ends, points, crossed, kinds, indices, masks, number, active, known_keys,
                           known_values, closed_keys, closed_values, nz, G, L, l, P, p, steps, touch_tol,
                           membership_tol, coefficient_tol, rows[:count])


@numba.njit(cache=True)
def _mark_way_back(A, b, ends, points, crossed, neighbour, number, row, tol):
    """Set ``crossed`` for the rows of region ``neighbour`` of the store (A, b, ends, points) that lie on
    the hyperplane of row ``row`` of region ``number`` with the opposite normal (equal to
    ``_PLANE_DECIMALS`` decimals: two regions compute a shared facet from different laws), and whose
    facet points region ``number`` contains within ``tol``: crossing them steps back into it."""
    here = 0 if number == 0 else ends[number - 1]
    A_here = A[here:ends[number]]
    b_here = b[here:ends[number]]
    n = A.shape[1]
    for r in range(0 if neighbour == 0 else ends[neighbour - 1], ends[neighbour]):
        same = round(b[r], _PLANE_DECIMALS) == -round(b_here[row], _PLANE_DECIMALS)
        for c in range(n):
            if not same:
                break
            same = round(A[r, c], _PLANE_DECIMALS) == -round(A_here[row, c], _PLANE_DECIMALS)
        if same and polytope.max_violation(A_here, b_here, points[r]) <= tol:
            crossed[r] = True


@numba.njit(cache=True)
def _mark_ways_back(A, b, ends, points, crossed, neighbours, number, rows, tol):
    """:func:`_mark_way_back` for each pair (``neighbours[q]``, ``rows[q]``): one call per region."""
    for q in range(rows.size):
        _mark_way_back(A, b, ends, points, crossed, neighbours[q], number, rows[q], tol)


@numba.njit(cache=True)
def _starts_across(centre, normal, point, steps):
    """The points a neighbour across a facet is built from (``_Explorer._starts``): the facet's centre
    stepped across by each of ``steps``, then the facet's point."""
    starts = np.empty((steps.size + 1, centre.size))
    for q in range(steps.size):
        for c in range(centre.size):
            starts[q, c] = centre[c] + steps[q] * normal[c]
    starts[steps.size] = point
    return starts


@numba.njit(cache=True)
def _new_guesses(kinds, indices, offset, count, mask, full, closed_keys, closed_values, guessed_keys,
                 guessed_values, A, b, points, steps, centred):
    """The facets of a region (its ``count`` rows from ``offset`` in the row store, its active set
    ``mask``) across which lies a combinatorial neighbour neither built, nor failing LICQ
    (``closed_*``), nor guessed before (``guessed_*``, which receives them: room for ``count`` more
    must be reserved), in row order. None lies across a parameter-set row, nor across a primal row
    when the active set is ``full``. With ``centred``, for each of them also the starts of
    :func:`_starts_across` and then the facet's centre, as one array (rows × (steps + 2) × nθ): one
    call, where each facet's guess, centre and starts had taken several numpy calls."""
    rows = np.empty(count, np.int64)
    found = 0
    guess = np.empty(mask.size, np.int64)
    for row in range(count):
        kind = kinds[offset + row]
        if kind == 2 or (kind == 0 and full):
            continue
        i = indices[offset + row]
        guess[:] = mask
        bit = np.int64(1) << (i % WORD_BITS)
        if kind == 0:
            guess[i // WORD_BITS] |= bit
        else:
            guess[i // WORD_BITS] &= ~bit
        if lookup(closed_keys, closed_values, guess) >= 0:
            continue
        if not insert(guessed_keys, guessed_values, guess, 1):
            continue
        rows[found] = row
        found += 1
    n = A.shape[1]
    starts = np.empty((found if centred else 0, steps.size + 2, n))
    for q in range(starts.shape[0]):
        row = rows[q]
        centre = polytope.facet_centre(A, b, row, points[row])
        starts[q, :steps.size + 1] = _starts_across(centre, A[row], points[row], steps)
        starts[q, steps.size + 1] = centre
    return rows[:found], starts


def _with(active: tuple[int, ...], i: int) -> tuple[int, ...]:
    """The ascending active set with constraint i added."""
    at = bisect.bisect_left(active, i)
    return active[:at] + (i,) + active[at:]


def _exchange(active: tuple[int, ...], leaving: int, entering: int) -> tuple[int, ...]:
    """The ascending active set with constraint ``leaving`` removed and ``entering`` added."""
    return _with(_without(active, active.index(leaving)), entering)


def _without(active: tuple[int, ...], at: int) -> tuple[int, ...]:
    """The active set less its entry at position ``at``."""
    return active[:at] + active[at + 1:]


@numba.njit(cache=True)
def _row_origins_of(active: np.ndarray, m: int, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kind and origin of each of ``rows`` of the stacked system [rows_A; P] θ ≤ [rows_b; p] of the law of
    ``active`` (m constraints): 0 and the constraint for a primal row (one per inactive constraint,
    ascending), 1 and the constraint for a dual row (one per active one), 2 and the parameter-set row
    for the rest."""
    primal = m - active.size
    inactive = np.empty(primal, np.int64)
    taken = 0
    for i in range(m):
        if taken < active.size and active[taken] == i:
            taken += 1
        else:
            inactive[i - taken] = i
    kinds = np.empty(rows.size, np.int64)
    indices = np.empty(rows.size, np.int64)
    for q in range(rows.size):
        r = rows[q]
        if r < primal:
            kinds[q], indices[q] = 0, inactive[r]
        elif r < m:
            kinds[q], indices[q] = 1, active[r - primal]
        else:
            kinds[q], indices[q] = 2, r - m
    return kinds, indices


@dataclass
class _Region:
    # Not the law itself: its buffer holds every row of the region before the redundant ones go (m·nθ
    # numbers, ~4 KB at MPQP1's sizes), and the optimiser, multipliers and centre are in the law store.
    active: tuple[int, ...]
    multipliers: int  # offset of its multipliers' rows in the explorer's law store
    A: np.ndarray  # irredundant, unit-norm rows (scaled units)
    b: np.ndarray
    # Per row, as lists (each crossing reads one entry): 0 primal row, 1 dual row, 2 parameter-set row;
    # and the constraint (or parameter row) it comes from.
    kinds: list[int]
    indices: list[int]
    points: np.ndarray  # a point of each facet, in its relative interior
    offset: int  # of its first row in the explorer's row store


class _Explorer:
    def __init__(self, problem: MPQP, settings: SolverSettings, progress: ProgressCallback | None,
                 helpers: contextlib.ExitStack | None = None) -> None:
        self.problem = problem
        self.settings = settings
        self.progress = progress
        self.algebra = ActiveSetAlgebra(problem)
        self.dual_qp = DualActiveSetQP(problem)
        self.point_solver = PointSolver(problem)
        self.feasibility = self.point_solver.feasible
        P, p = problem.parameter_constraints()
        self.P, self.p, _ = polytope.normalise(P, p)
        self.regions: list[_Region] = []
        self.seen: set[tuple[int, ...]] = set()
        self.queue: deque[int] = deque()  # regions whose facets are still to be crossed
        self._queued_facets = 0
        self.boundary: list[tuple[np.ndarray, float]] = []
        self.started = time.perf_counter()
        self.rows = _RowStore(problem.ntheta)
        self.laws = _LawStore(problem.nz, problem.ntheta, problem.m)
        # region_of_active for the kernels (written with it, by _index_region), and the active sets whose
        # law is never built again (written where seen and _dependent grow).
        self.region_of_active: dict[tuple[int, ...], int] = {}
        self._known = ActiveSetIndex(problem.m)
        self._closed = ActiveSetIndex(problem.m)
        self.regions_of_law: dict[bytes, list[int]] = {}
        self.rng = np.random.default_rng(0)
        self._supports: dict[bytes, float | None] = {}  # h(a) by _normal_key(a); None: no LP optimum
        self._support_lp: FixedPolytopeLP | None = None  # over (z, s), made at the first support
        # The rows of that LP, (G, g), and at unit norm, made at the first support.
        self._support_rows: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._last_guess: tuple[tuple[int, ...] | None, ActiveSetLaw | None] = (None, None)
        self._dependent: set[tuple[int, ...]] = set()  # guessed active sets that fail LICQ
        # With processes=2, each combinatorial neighbour guessed and not built yet: the (region, facet)
        # it lies across.
        self._guessed_at: dict[tuple[int, ...], tuple[int, int]] = {}
        self._guessed = ActiveSetIndex(problem.m)  # every active set ever in _guessed_at, for kernels
        # With processes=2, the facet centres computed for the guesses sent to the prefetch, by region and
        # row, until the region's facets are crossed: the crossing from that centre needs the same point.
        self._centres: dict[int, dict[int, np.ndarray]] = {}
        self.prefetch: RegionPrefetch | None = None  # a second process building those ahead
        self._helpers = helpers  # which stops the prefetch; with processes=2

    # -- limits and progress -------------------------------------------------------------------
    def _check_limits(self) -> None:
        if len(self.regions) > self.settings.max_regions:
            raise RegionLimitExceeded(self.settings.max_regions, len(self.regions))
        if time.perf_counter() - self.started > self.settings.time_limit:
            raise TimeLimitExceeded(self.settings.time_limit, len(self.regions))

    def _report(self) -> None:
        if self.progress is not None and len(self.regions) % self.settings.progress_every == 0:
            self.progress(len(self.regions), self._queued_facets)

    # -- point location among the regions found so far ----------------------------------------
    def _locate(self, s: np.ndarray, tol: float = MEMBERSHIP_TOL, loose: float | None = None) -> int | None:
        return self.rows.first_containing(s, tol, loose)

    def _in_parameter_set(self, s: np.ndarray) -> bool:
        return polytope.max_violation(self.P, self.p, s) <= MEMBERSHIP_TOL

    # -- regions ------------------------------------------------------------------------------
    def _build(self, active: tuple[int, ...], interior: np.ndarray | None = None,
               law: ActiveSetLaw | None = None) -> int | None:
        """Build and queue the region of ``active``; its index, or None when lower-dimensional.

        ``interior``, a point known to lie in the region (or on its boundary), spares the Chebyshev LP
        when it is farther than ``RADIUS_TOL`` from every row, and is that LP's start otherwise.
        """
        if active in self.seen:
            return None
        self.seen.add(active)
        self._closed[active] = 1
        law = law or self._law(active)
        found = self._facets(law, interior)
        if found is None:
            return None
        rows, A, b, facet_points, center, radius = found
        # z*(θ) is unique, so two active sets whose regions overlap in their interiors (a constraint
        # duplicated, or a positive multiple of another) have the same affine law: keep the first region.
        key = _law_key(law)
        for other in self.regions_of_law.get(key, ()):
            if self._contains(other, center, tol=-0.5 * radius):
                self._index_region(active, other)
                return other
        active_array = np.array(active, dtype=np.int64)
        offset = self.rows.append(A, b, facet_points, active_array, self.problem.m, rows)
        multipliers = self.laws.append(law, active_array, center, radius)
        self.regions.append(_Region(active, multipliers, A, b, *self.rows.origins_at(offset, b.size),
                                    facet_points, offset))
        number = len(self.regions) - 1
        self._index_region(active, number)
        self.regions_of_law.setdefault(key, []).append(number)
        self.queue.append(number)
        self._queued_facets += rows.size
        if self._helpers is not None:
            self._note_neighbours(number)
        self._check_limits()
        self._report()
        return number

    def _law(self, active: tuple[int, ...], licq_known: bool = True) -> ActiveSetLaw | None:
        """The law of ``active``: from its head when the prefetch computed it (the same numbers, without
        the KKT solve; the prefetch built it only if it satisfies LICQ). Unless ``licq_known``, None
        when ``active`` fails LICQ."""
        head = None if self.prefetch is None else self.prefetch.law_head(active)
        if head is not None:
            return self.algebra.law_from_head(active, head)
        return self.algebra.law(active) if licq_known or self.algebra.independent(active) else None

    def _index_region(self, active: tuple[int, ...], number: int) -> None:
        self.region_of_active[active] = number
        self._known[active] = number

    def _facets(self, law: ActiveSetLaw, interior: np.ndarray | None) -> polytope.Facets:
        """``polytope.region_facets`` of the law's region from ``interior``; with processes=2, from the
        starts fixed when it was guessed, if it was (the prefetch's answer, when it has arrived)."""
        facet = self._guessed_at.pop(law.active, None)
        if facet is not None:
            answer = NOT_BUILT if self.prefetch is None else self.prefetch.answer(law.active)
            if answer is NOT_BUILT:
                answer = facets_from_starts(law, self._starts(*facet), self.P, self.p)
            if answer is not NOT_BUILT:
                return answer
        return polytope.region_facets(law.rows_A, law.rows_b, self.P, self.p, interior, MEMBERSHIP_TOL)

    def _starts(self, number: int, row: int) -> np.ndarray:
        """Where the neighbour across facet ``row`` of region ``number`` is built from: the points the
        crossing from the facet's centre steps to (``_STEPS``, the starts a one-process run mostly has),
        then the facet's point itself, on the neighbour's boundary."""
        region = self.regions[number]
        return _starts_across(self._facet_centre(number, row), region.A[row], region.points[row], _STEP_ARRAY)

    def _facet_centre(self, number: int, row: int) -> np.ndarray:
        """``polytope.facet_centre`` of facet ``row`` of region ``number``, from the facet's point; with
        processes=2, the one kept when a guess across it went to the prefetch (its crossing would
        compute it again)."""
        cached = self._centres.get(number, {}).get(row)
        if cached is not None:
            return cached
        region = self.regions[number]
        return polytope.facet_centre(region.A, region.b, row, region.points[row])

    def _note_neighbours(self, number: int) -> None:
        """With processes=2: note the facet of region ``number`` across which each combinatorial
        neighbour not guessed before lies, and send it to the prefetch. Fixing the start of its facet
        LPs (:meth:`_starts`) when it is guessed, not when it is built, makes the partition the same
        whichever process builds it. The prefetch starts once ``PREFETCH_AFTER_REGIONS`` regions are
        found, with every guess noted and not built by then. A constraint entering a full active set
        (|𝒜| = n_z) fails LICQ: the neighbour there is an exchange, found by a point solve."""
        region = self.regions[number]
        active = region.active
        self._guessed.reserve(len(region.kinds))
        rows, starts = _new_guesses(*self.rows.origins(), region.offset, len(region.kinds),
                                    self.laws.masks()[number], len(active) == self.problem.nz,
                                    self._closed.keys, self._closed.values, self._guessed.keys,
                                    self._guessed.values, region.A, region.b, region.points, _STEP_ARRAY,
                                    self.prefetch is not None)
        self._guessed.inserted(rows.size)
        for q, row in enumerate(rows.tolist()):
            kind, index = region.kinds[row], region.indices[row]
            guess = _with(active, index) if kind == 0 else _without(active, active.index(index))
            self._guessed_at[guess] = (number, row)
            if self.prefetch is not None:
                self._centres.setdefault(number, {})[row] = starts[q, -1]
                self.prefetch.send(guess, starts[q, :-1])
        if self.prefetch is None and len(self.regions) >= PREFETCH_AFTER_REGIONS:
            self.prefetch = self._helpers.enter_context(RegionPrefetch(self.problem, self.P, self.p))
            for guess, facet in self._guessed_at.items():
                self.prefetch.send(guess, self._starts(*facet))

    def _region_at(self, s: np.ndarray, guess: tuple[int, ...] | None,
                   independent: bool = False, near: int | None = None) -> int | None:
        """The region containing s, built if new; ``_INFEASIBLE`` when the point solve (its
        infeasibility confirmed by an LP) finds no z at s; None when no region could be identified.

        ``guess`` is a likely active set at s; ``independent`` when the guess is known to satisfy LICQ
        (a subset of a region's active set); ``near`` a region s lies just outside (the one crossed).
        """
        if guess is not None:
            known = self.region_of_active.get(guess)
            if known is not None and self._contains(known, s):
                return known
            law = self._guess_law(guess, independent)
            if law is not None:
                if polytope.max_violation(law.rows_A, law.rows_b, s) <= MEMBERSHIP_TOL:
                    built = self._build(guess, interior=s, law=law)
                    if built is not None and self._contains(built, s):
                        return built
        # The point solve (~10 µs compiled) and the look-up of its active set cost the same at any
        # number of regions, while testing every region found so far grows with them: ~15 ms a scan at
        # 2·10⁵ regions (a cache miss a region), 12 s of MPQP1 #2's 45th to 90th second. So the scan
        # comes last, after the point solves at points perturbed around s; a perturbed point where the
        # QP is infeasible says nothing of s.
        for attempt in range(_PERTURB_TRIES):
            point = s if attempt == 0 else s + self.rng.uniform(-1, 1, s.size) * RADIUS_TOL * 10
            z, active = self._solve_at(point)
            if z is None:
                if attempt == 0:
                    return _INFEASIBLE
                continue
            if active is None:
                active = self.algebra.identify(z, point)
            built = self.region_of_active.get(active)
            if built is None:
                built = self._build(active, interior=point)
            if built is not None and self._contains(built, s, tol=_NEAR_MISS_TOL):
                return built
            if attempt == 0:
                known = self._adjacent_containing(s, active, near)
                if known is not None:
                    return known
        return self._locate(s, loose=_NEAR_MISS_TOL)

    def _adjacent_containing(self, s: np.ndarray, active: tuple[int, ...], near: int | None) -> int | None:
        """Of the regions that most often hold s when the active set found at s gives a lower-dimensional
        region (``near``, and those of ``active`` less one constraint), the first found that contains s;
        None when none does. On MPQP1 #32 they held s for 148 of 187 such points, each a scan of every
        region otherwise (14 % of the time at 1.7·10⁵ regions)."""
        candidates = [] if near is None else [near]
        for at in range(len(active)):
            known = self.region_of_active.get(_without(active, at))
            if known is not None:
                candidates.append(known)
        return min((c for c in candidates if self._contains(c, s)), default=None)

    def _settled(self, s: np.ndarray) -> DualResult | None:
        """The dual active-set method's answer at s (~10 µs compiled) when it settles the QP: optimal,
        or infeasible with a certificate that proves it; None otherwise."""
        result = self.dual_qp(s)
        if result.status == OPTIMAL:
            return result
        proven = result.status == INFEASIBLE and self.feasibility.proves_infeasible(result.certificate, s)
        return result if proven else None

    def _solve_at(self, s: np.ndarray) -> tuple[np.ndarray | None, tuple[int, ...] | None]:
        """z*(s) and, where the dual method finds it strictly complementary, the optimal active set
        (else None); (None, None) when the QP is infeasible at s. piqp (with its LP) is the fallback."""
        result = self._settled(s)
        if result is None:
            return self.point_solver(s), None
        return result.z, result.active

    def _feasible(self, s: np.ndarray) -> bool:
        """Whether the QP has a feasible z at s: the dual method's verdict, else an LP's."""
        result = self._settled(s)
        return self.feasibility(s) if result is None else result.status == OPTIMAL

    def _contains(self, number: int, s: np.ndarray, tol: float = MEMBERSHIP_TOL) -> bool:
        r = self.regions[number]
        return polytope.max_violation(r.A, r.b, s) <= tol

    # -- exploration --------------------------------------------------------------------------
    def _cross_facets(self, number: int) -> None:
        """Cross, in row order, every facet of region ``number`` not marked as leading back.

        The crossings into regions already known (most of them) are planned for all facets at once, in
        one compiled call (:func:`_plan_region`): a Python loop over the facets cost more than the
        arithmetic. A crossing that builds a region can make a later facet's neighbour known, so after
        one the later facets whose answer could change are planned again, one by one: the regions
        found, and their order, are those of crossing each facet in turn. The facets of neighbours
        that lead back here are marked after the last crossing, in one call: marks are read only when
        a region's own crossings begin, and this region's began already.
        """
        region = self.regions[number]
        active = region.active  # ascending, as every active set here
        plan = _plan_region(*self._plan_data(number), region.offset)
        rows, neighbours, tested, leaving, sliver = plan.tolist()
        known_before = len(self.region_of_active)
        way_back: tuple[list[int], list[int]] = ([], [])  # (neighbour, row) of each exchange found
        for q, row in enumerate(rows):
            neighbour, j = neighbours[q], leaving[q]
            if neighbour >= 0 and not sliver[q] and (j < 0 or len(self.region_of_active) == known_before):
                if j >= 0:  # an exchange, which no region built since the plan can change
                    way_back[0].append(neighbour)
                    way_back[1].append(row)
                continue  # settled, with no sliver to try
            kind, index = region.kinds[row], region.indices[row]
            guess = _with(active, index) if kind == 0 else _without(active, active.index(index))
            if (tested[q] < 0 or j >= 0) and len(self.region_of_active) != known_before and (
                    guess in self.region_of_active
                    or (j >= 0 and self.region_of_active.get(_exchange(active, j, index), -1) != tested[q])):
                (_,), (neighbour,), _, (j,), (sliver[q],) = _plan_crossings(
                    *self._plan_data(number), np.array([row], dtype=np.int64)).tolist()
            if neighbour >= 0:
                if j >= 0:  # an exchange; else the way back is marked already
                    way_back[0].append(neighbour)
                    way_back[1].append(row)
                if sliver[q]:
                    self._build_sliver(guess, region.points[row], independent=kind == 1)
            else:
                self._cross_from_centre(number, row, guess)
        if way_back[0]:
            _mark_ways_back(*self.rows.buffers(), np.array(way_back[0], dtype=np.int64), number,
                            np.array(way_back[1], dtype=np.int64), _TOUCH_TOL)
        self._centres.pop(number, None)

    def _plan_data(self, number: int) -> tuple:
        """The arguments of :func:`_plan_crossings` before ``rows``, for region ``number``."""
        region = self.regions[number]
        active = region.active
        return (*self.rows.buffers(), *self.rows.origins(), self.laws.masks(), number,
                np.array(active, dtype=np.int64), self._known.keys, self._known.values, self._closed.keys,
                self._closed.values, self.problem.nz, self.dual_qp.gram,
                *self.laws.multipliers(region.multipliers, len(active)), self.P, self.p, _KNOWN_STEPS,
                _TOUCH_TOL, MEMBERSHIP_TOL, EXCHANGE_COEFFICIENT)

    def _cross_from_centre(self, number: int, row: int, guess: tuple[int, ...]) -> None:
        """Cross facet ``row`` of region ``number`` (of combinatorial neighbour ``guess``) from the facet's
        centre, away from its boundary, by steps that shrink until the region found touches the facet."""
        region = self.regions[number]
        normal = region.A[row]
        kind = region.kinds[row]
        if self._on_boundary(normal, float(region.b[row])):
            self.boundary.append((normal, float(region.b[row])))
            return
        point = self._facet_centre(number, row)
        for step in _STEPS:
            s = point + step * normal
            if not self._in_parameter_set(s):
                if self._in_parameter_set(point + _STEPS[-1] * normal):
                    continue
                self.boundary.append((normal, float(region.b[row])))
                return
            neighbour = self._region_at(s, guess, independent=kind == 1, near=number)
            # piqp may "solve" a QP that is infeasible by less than its tolerance, leaving no region
            # to identify: then the LP decides (an infeasible verdict was already LP-confirmed).
            if neighbour == _INFEASIBLE or (neighbour is None and not self._feasible(s)):
                # A facet point near a corner of the neighbour can step past the neighbour's far side
                # and out of 𝓕 (MPQP1 #50: a sliver 7e-4 wide): the facet bounds 𝓕 only when the
                # shortest step leaves 𝓕 too.
                if step != _STEPS[-1] and self._feasible(point + _STEPS[-1] * normal):
                    continue
                self.boundary.append((normal, float(region.b[row])))
                # So that the facets on this hyperplane need no crossing; from the facet's centre and
                # its optimiser there, a point of the LP's polytope.
                self._support_value(normal, np.r_[self.laws.optimiser(number, point), point])
                return
            if neighbour is None:
                return
            if self._contains(neighbour, point, tol=_TOUCH_TOL):
                self._skip_way_back(neighbour, number, row)
                if self.regions[neighbour].active != guess:
                    self._build_sliver(guess, point, independent=kind == 1)
                return
        # The neighbour found at the smallest step still does not reach the facet: a sliver thinner
        # than that step lies between. It is found only if another facet or the coverage pass leads
        # into it; such slivers are why a region count can differ from another solver's.

    def _build_sliver(self, guess: tuple[int, ...], point: np.ndarray, independent: bool) -> None:
        """Build the combinatorial neighbour ``guess`` of a facet when its law holds at the facet point,
        though the step across found another region touching that point: the guess may be a sliver
        thinner than the step (MPQP1 #1: one 3.7e-7 wide), whose full dimension the Chebyshev LP
        decides. A guess that holds only at points off the facet is not adjacent there."""
        law = self._guess_law(guess, independent)
        if law is not None and polytope.max_violation(law.rows_A, law.rows_b, point) <= MEMBERSHIP_TOL:
            self._build(guess, interior=point, law=law)

    def _guess_law(self, guess: tuple[int, ...], independent: bool) -> ActiveSetLaw | None:
        """The law of a guessed active set not yet built, or None when it was, or fails LICQ. The last
        one is kept: one crossing asks for its guess at every step and again for the sliver test. So
        are the sets that fail LICQ: a failing test takes the SVD (~16 µs), and MPQP1 #62 asked 15 633
        times about 7499 such sets, the sliver tests of exchanges across both sides of a facet."""
        if guess in self.seen or guess in self._dependent:
            return None
        if self._last_guess[0] != guess:
            law = self._law(guess, licq_known=independent)
            if law is None:
                self._dependent.add(guess)
                self._closed[guess] = 1
            self._last_guess = (guess, law)
        return self._last_guess[1]

    def _skip_way_back(self, neighbour: int, number: int, row: int) -> None:
        """Mark the neighbour's facets on the hyperplane of facet ``row`` of region ``number`` whose points
        ``number`` contains: crossing them would step into ``number`` and find nothing new. A facet of
        the neighbour that reaches beyond ``number`` (a partition need not be face-to-face) keeps its
        crossing."""
        _mark_way_back(*self.rows.buffers(), neighbour, number, row, _TOUCH_TOL)

    def _seed(self, s: np.ndarray) -> bool:
        """Start (or restart) the exploration from a point; False when s is infeasible."""
        return self._region_at(s, None) not in (None, _INFEASIBLE)

    def run(self) -> None:
        """Explore the partition from a feasible start, then from points no region covers yet."""
        start = self._initial_point()
        if not self._seed(start):
            for _ in range(_PERTURB_TRIES * 4):
                if self._seed(np.clip(start + self.rng.uniform(-0.1, 0.1, start.size), -1, 1)):
                    break
            else:
                raise InfeasibleProblemError(
                    "could not find a full-dimensional critical region: the feasible parameter set "
                    "may have an empty interior"
                )
        self._drain()
        self._cover()
        if self.progress is not None:
            self.progress(len(self.regions), 0)

    def _drain(self) -> None:
        while self.queue:
            number = self.queue.popleft()
            self._cross_facets(number)
            self._queued_facets -= self.regions[number].b.size
            self._check_limits()

    def _cover(self) -> None:
        """Seed the exploration from sampled feasible points that no region contains yet."""
        n = self.problem.ntheta
        samples = self.rng.uniform(-1, 1, (_COVERAGE_SAMPLES_PER_DIM * n, n))
        A_f, b_f = self.feasible_set()
        samples = samples[np.all(samples @ A_f.T <= b_f - MEMBERSHIP_TOL, axis=1)]
        for s in samples[~self._covered(samples)]:
            self._check_limits()
            if self._locate(s, tol=0.0) is None and self._seed(s):
                self._drain()

    def _covered(self, samples: np.ndarray) -> np.ndarray:
        """For each sample, whether some region found so far contains it, or the QP is proven infeasible
        there (no region can).

        Most samples are settled by a point solve: the region of its strictly complementary active set
        contains the sample. That costs the same at any number of regions, while testing the regions
        grew with them (MPQP1 #47: 70 000 regions, 3200 samples, about 20 s). The rest are tested
        against the regions by :meth:`_contained`.
        """
        covered = np.zeros(samples.shape[0], dtype=bool)
        for i, s in enumerate(samples):
            result = self._settled(s)
            if result is None:
                continue
            if result.status != OPTIMAL:
                covered[i] = True
            elif result.active is not None:
                known = self.region_of_active.get(result.active)
                covered[i] = known is not None and self._contains(known, s, tol=0.0)
        rest = np.flatnonzero(~covered)
        covered[rest] = self._contained(samples[rest])
        return covered

    def _contained(self, samples: np.ndarray) -> np.ndarray:
        """For each sample, whether some region found so far contains it.

        Regions are tested largest first, in groups of about ``_COVER_BLOCK_ENTRIES`` row × sample
        entries, each against the samples still uncovered: most samples fall in the few largest regions
        and then drop out, so the many small regions meet only the rest.
        """
        A, b, ends = self.rows.view()
        starts = np.r_[0, ends[:-1]]
        covered = np.zeros(samples.shape[0], dtype=bool)
        remaining = np.arange(samples.shape[0])
        *_, radii = self.laws.view()
        order = np.argsort(-radii, kind="stable")
        at = 0
        while at < order.size and remaining.size:
            group = [order[at]]
            entries = (ends[order[at]] - starts[order[at]]) * remaining.size
            at += 1
            while at < order.size and entries < _COVER_BLOCK_ENTRIES:
                group.append(order[at])
                entries += (ends[order[at]] - starts[order[at]]) * remaining.size
                at += 1
            rows = np.concatenate([np.arange(starts[g], ends[g]) for g in group])
            lengths = np.array([ends[g] - starts[g] for g in group])
            outside = (A[rows] @ samples[remaining].T > b[rows, None]).astype(np.int32)
            inside = np.any(np.add.reduceat(outside, np.r_[0, np.cumsum(lengths)[:-1]], axis=0) == 0, axis=0)
            covered[remaining[inside]] = True
            remaining = remaining[~inside]
        return covered

    def _initial_point(self) -> np.ndarray:
        """A parameter, as deep inside the feasible set as an LP over (z, s, t) can put it."""
        p = self.problem
        n, m = p.nz, p.m
        cost = np.zeros(n + p.ntheta + 1)
        cost[-1] = -1.0
        A_ub = np.vstack([
            np.hstack([p.A, -p.B, np.ones((m, 1))]),
            np.hstack([np.zeros((self.P.shape[0], n)), self.P, np.ones((self.P.shape[0], 1))]),
        ])
        b_ub = np.concatenate([p.b, self.p])
        x = linprog(cost, A_ub, b_ub, np.full(cost.size, -np.inf), np.r_[np.full(cost.size - 1, np.inf), 1.0])
        if x is None or x[-1] < -MEMBERSHIP_TOL:
            raise InfeasibleProblemError(
                "no parameter in the parameter set admits a feasible z: check b, B and the parameter box"
            )
        return x[n:n + p.ntheta]

    def feasible_set(self) -> tuple[np.ndarray, np.ndarray]:
        """𝓕 = {s : A_𝓕 s ≤ b_𝓕}: the parameter set and the boundary facets found so far, deduplicated.

        A facet is recorded as a boundary when the step across it lands where the QP is infeasible,
        but near a corner of 𝓕 that step can leave 𝓕 through another face. Each candidate aᵀs ≤ c is
        therefore kept only if it supports 𝓕: the LP  h = max aᵀs  s.t.  A z − B s ≤ b,  P s ≤ p  has
        h ≤ c + ``_SUPPORT_SLACK``. It is kept as aᵀs ≤ max(c, h), so that no feasible s is cut off
        (MPQP1 #5: the centres of two regions, of radius 3e-7 and 1e-6, lay 1.4e-7 and 5.6e-8 beyond
        the recorded facets).
        """
        A, b = self.P, self.p
        if self.boundary:
            A_c = np.array([a for a, _ in self.boundary])
            c = np.array([c for _, c in self.boundary])
            # The loosest record of each normal decides, and only supports join the parameter set's
            # rows: a tighter record that does not support 𝓕 must not displace a row that does.
            offsets = [(i, self._support(A_c[i], c[i])) for i in polytope.unique_rows(A_c, -c)]
            kept = [(i, offset) for i, offset in offsets if offset is not None]
            A = np.vstack([A, A_c[[i for i, _ in kept]]])
            b = np.concatenate([b, [offset for _, offset in kept]])
        rows = polytope.unique_rows(A, b)
        return A[rows], b[rows]

    def _on_boundary(self, normal: np.ndarray, offset: float) -> bool:
        """Whether the facet {normalᵀs = offset} of a region lies on the boundary of 𝓕, as far as the
        support values computed so far tell (the normals of facets already found to bound 𝓕): 𝓕 is
        convex, so a facet on the boundary lies on a hyperplane that supports 𝓕, offset = h(normal).
        A feasible strip beyond it thinner than ``RADIUS_TOL`` could hold no full-dimensional region.
        MPQP1 #7's 𝓕 has 1739 facets, met by 31 845 of its 45 631 crossings from a facet's centre."""
        h = self._supports.get(_normal_key(normal))
        return h is not None and abs(offset - h) <= RADIUS_TOL

    def _support_value(self, a: np.ndarray, start: np.ndarray | None = None) -> float | None:
        """h(a) = max aᵀs  s.t.  A z − B s ≤ b,  P s ≤ p  (the support of 𝓕 along a); None when the LP
        finds no optimum. From ``start``, a point (z, s) of the LP's polytope (to rounding), by the
        compiled ascent when its multipliers certify the optimum (``polytope.support_by_ascent``: ~15×
        faster than HiGHS's warm-started simplex, which MPQP1 #88 ran 10⁴ times), else by HiGHS."""
        key = _normal_key(a)
        if key not in self._supports:
            p = self.problem
            if self._support_rows is None:
                parameter_rows = np.hstack([np.zeros((self.P.shape[0], p.nz)), self.P])
                G = np.vstack([np.hstack([p.A, -p.B]), parameter_rows])
                g = np.concatenate([p.b, self.p])
                G_unit, g_unit, _ = polytope.normalise(G, g)
                self._support_rows = (G, g, G_unit, g_unit)
            G, g, G_unit, g_unit = self._support_rows
            cost = np.r_[np.zeros(p.nz), a]
            decided, h = False, 0.0
            if start is not None:
                decided, h = polytope.support_by_ascent(G_unit, g_unit, cost, start)
            if not decided:
                if self._support_lp is None:
                    self._support_lp = FixedPolytopeLP(G, g)
                x = self._support_lp(-cost)
                h = None if x is None else float(a @ x[p.nz:])
            self._supports[key] = h
        return self._supports[key]

    def _support(self, a: np.ndarray, c: float) -> float | None:
        """max(c, h) for the support h of 𝓕 along a, or None when aᵀs ≤ c does not support 𝓕."""
        h = self._support_value(a)
        return None if h is None or h > c + _SUPPORT_SLACK else max(c, h)


def _normal_key(a: np.ndarray) -> bytes:
    """A hash key of a unit normal, to ``_NORMAL_DECIMALS`` decimals."""
    return _rounded_normal(a).tobytes()


@numba.njit(cache=True)
def _rounded_normal(a: np.ndarray) -> np.ndarray:
    """a rounded to ``_NORMAL_DECIMALS`` decimals (compiled: numpy's round cost ~5 µs a call)."""
    rounded = np.empty(a.size)
    for i in range(a.size):
        rounded[i] = round(a[i], _NORMAL_DECIMALS) + 0.0  # + 0.0 folds −0.0 into 0.0
    return rounded


def solve(
    problem: MPQP,
    outputs: Sequence[int] | None = None,
    settings: SolverSettings | None = None,
    progress: ProgressCallback | None = None,
) -> ExplicitLaw:
    """The exact explicit solution z*(θ) of ``problem`` over its feasible parameter set.

    Parameters
    ----------
    problem: the mp-QP.
    outputs: indices of z that the law applies (for an MPC, the first input); regions whose applied
        law coincides merge in the search tree. Default: all of z.
    settings: limits (``max_regions``, ``time_limit``) and the progress period.
    progress: called with (regions found, facets queued) during the exploration.

    Raises
    ------
    InvalidProblemError, InfeasibleProblemError, RegionLimitExceeded, TimeLimitExceeded
    """
    settings = settings or SolverSettings()
    selected = tuple(range(problem.nz)) if outputs is None else tuple(int(i) for i in outputs)
    if not selected or any(not 0 <= i < problem.nz for i in selected):
        raise InvalidProblemError(f"outputs must be indices in [0, {problem.nz}), got {list(selected)}")
    scaled, c, d = problem.scaled()
    with _COLLECTOR.paused():
        with contextlib.ExitStack() as helpers:  # the prefetch ends with the exploration
            explorer = _Explorer(scaled, settings, progress, helpers if settings.processes == 2 else None)
            explorer.run()
        A_f, b_f = explorer.feasible_set()
        regions = _to_theta_units(explorer.rows, explorer.laws, explorer.algebra, c, d)
    F_A, F_b = _rows_to_theta(A_f, b_f, c, d)
    return ExplicitLaw.from_regions(problem, regions, selected, F_A, F_b,
                                    seconds=time.perf_counter() - explorer.started)


class _CollectorPause:
    """Python's cyclic garbage collector switched off while any solve runs, and back as it was after
    the last one ends, whichever thread runs them.

    An exploration keeps ~10⁶ tuples, arrays and records alive and puts none of them in a reference
    cycle, yet every full collection walks all of them: 2.6 % of MPQP1 #28's solve (1.15 s of 44 s in
    1024 collections), a share that grows with the regions. Reference counting still frees everything
    that the exploration drops; a cycle made meanwhile waits for the next collection after the solve.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._running = 0
        self._was_enabled = False

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        with self._lock:
            if self._running == 0:
                self._was_enabled = gc.isenabled()
                gc.disable()
            self._running += 1
        try:
            yield
        finally:
            with self._lock:
                self._running -= 1
                if self._running == 0 and self._was_enabled:
                    gc.enable()


_COLLECTOR = _CollectorPause()


def _rows_to_theta(
    A: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, in_place: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Rows A s ≤ b in scaled s = (θ − c)/d, rewritten in θ (each row keeps unit norm in s); with
    ``in_place``, into A and b themselves."""
    if not in_place:
        A, b = A.copy(), b.copy()
    A /= d
    b += A @ c
    return A, b


def _to_theta_units(
    rows: _RowStore, laws: _LawStore, algebra: ActiveSetAlgebra, c: np.ndarray, d: np.ndarray
) -> RegionTable:
    """The regions found in scaled s = (θ − c)/d (their rows in ``rows``, their laws in ``laws``), with
    their rows, laws and value functions rewritten in θ, batched over the regions. The rows are
    rewritten in place: the exploration that stored them has ended, and a copy of 10⁶ rows costs
    more in page faults than in arithmetic."""
    K_s, k_s, L_s, l_s, centres_s, radii = laws.view()
    Q_s, q_s, c_s = algebra.value_functions(K_s, k_s)
    K = K_s / d
    k = k_s - K @ c
    # With s = D⁻¹(θ − c): Q_v = D⁻¹ Q_s D⁻¹, q_v = D⁻¹ q_s − Q_v c, c_v = c_s − q_sᵀ D⁻¹c + ½ cᵀ Q_v c.
    Q_v = Q_s * np.outer(1.0 / d, 1.0 / d)
    q_v = q_s / d - Q_v @ c
    c_v = c_s - q_s @ (c / d) + 0.5 * ((c / d) @ Q_s) @ (c / d)
    A_s, b_s, ends = rows.view()
    A, b = _rows_to_theta(A_s, b_s, c, d, in_place=True)
    L = L_s / d
    l = l_s - L @ c
    return RegionTable(A, b, ends.copy(), list(laws.active_sets), K, k, L, l, Q_v, q_v, c_v,
                       c + d * centres_s, radii.copy())
