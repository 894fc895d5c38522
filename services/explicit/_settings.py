"""Every tolerance and default of the compiler core, in one place.

All tolerances are absolute and apply to the *scaled* parameter space (the
parameter box mapped to [-1, 1]^nθ), so they are independent of the units of θ.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Chebyshev radius below which a polytope counts as lower-dimensional (empty interior).
RADIUS_TOL = 1e-7
#: Slack below which a constraint counts as active at a point.
ACTIVE_TOL = 1e-9
#: Slack, relative to a row's scale 1 + |b + Bθ| + |A||z|, within which a row is a candidate active row
#: at an optimiser z (``ActiveSetAlgebra.identify``, and the dual QP, so that both read the same set).
ACTIVE_CANDIDATE_SLACK = 1e3 * ACTIVE_TOL
#: Multiplier, relative to the largest gradient entry, below which a candidate row is not active.
ACTIVE_SUPPORT_MULTIPLIER = 1e-12
#: Multiplier above which an active constraint counts as strongly active.
MULTIPLIER_TOL = 1e-9
#: Tolerance when deciding that an inequality is redundant (implied by the others).
REDUNDANCY_TOL = 1e-9
#: Relative singular-value threshold for the linear independence (LICQ) of active rows.
LICQ_TOL = 1e-10
#: Conditioning (σ_min / max(σ_max, 1), from bounds) above which an active set passes LICQ without an
#: SVD: far above ``LICQ_TOL``, so Gram–Schmidt's rounding cannot change the verdict.
LICQ_SCREEN = 1e-6
#: Distance stepped across a facet (scaled units) to reach the neighbouring region.
FACET_STEP = 1e-5
#: Slack allowed when testing whether θ lies in a region or in the feasible set (scaled units).
MEMBERSHIP_TOL = 1e-8
#: Largest LP slack (relative to the constraint scale) at which a QP still counts as feasible at θ.
FEASIBILITY_TOL = 1e-9
#: Smallest eigenvalue of H (relative to the largest) accepted as positive definite.
PD_TOL = 1e-12
#: Two affine laws whose coefficients differ by less than this (relative) are one law.
LAW_MERGE_TOL = 1e-9


# --- the compiled dual active-set QP of services.explicit.dual_qp (the exploration's point solves) ---
#: Largest violation of a row, relative to 1 + |h_i| + |a_i|·|z|, that the QP's solution may keep.
DUAL_QP_FEASIBILITY = 1e-11
#: Schur complement g_p below this times G_pp: row p depends linearly on the working set (an angle
#: below ~1e-5 in the metric of H⁻¹). 1e-12 let near-dependent rows into W with multipliers of 1e11 on
#: infeasible QPs of MPQP1 #11; a wrong call costs only a fallback, since the KKT check guards z.
DUAL_QP_DEPENDENT = 1e-10
#: ... and a_p + Σ r_j a_j below this times the size of its terms (max norms), in plain coordinates.
DUAL_QP_COMBINATION = 1e-9
#: A final multiplier below −this (relative to the largest gradient entry) fails the KKT check.
DUAL_QP_MULTIPLIER = 1e-11
#: Iterations of one solve: this many per row and variable; degenerate cycling ends there.
DUAL_QP_ITERATIONS_PER_ROW = 5

# --- the compiled facet LP of services.explicit.polytope (an active-set ascent per row) ---
#: Iterations of one facet ascent: this many per row of the polytope, plus a constant.
FACET_ASCENT_ITERATIONS_PER_ROW = 10
FACET_ASCENT_ITERATIONS = 50
#: Newton steps towards each facet's analytic centre.
FACET_CENTRE_ITERATIONS = 5
#: Norm below which a row, orthogonalised against the working set, counts as dependent on it.
FACET_DEPENDENT_ROW = 1e-11
#: Norm of the projected objective (unit rows) below which the ascent is stationary on its face. Below
#: it the direction is mostly rounding (not orthogonal to the working set); over the box it changes the
#: objective by less than 6e-9 (nθ ≤ 8), within MEMBERSHIP_TOL.
FACET_STATIONARY = 1e-9
#: Multipliers below −this are negative (the dropped row may still be left for ascent).
FACET_MULTIPLIER_SIGN = 1e-11
#: A row blocks a direction d only when a_iᵀd exceeds this times |d|: a row whose part orthogonal to
#: the working set is smaller is dependent on it (and meets d only by rounding), so this stays above
#: ``FACET_DEPENDENT_ROW``. Passing such a row violates it by at most this times the step.
FACET_BLOCKING = 1e-10
#: A step shorter than this (scaled units) is degenerate, and Bland's rule picks the row to drop.
FACET_DEGENERATE_STEP = 1e-14
#: Relative difference under which two rays meet rows at the same distance (no unique first row).
FACET_RAY_TIE = 1e-12
#: Relative pivot below which Gaussian elimination reports a singular matrix.
FACET_PIVOT = 1e-14
#: Coefficient c_k of the ratio test (c = G_𝒜𝒜⁻¹ G_𝒜i; over a full active set a_i = Σ_k c_k a_k) above
#: which row k can leave when row i enters; the exchange it predicts is only a guess, checked against
#: the regions before it is used.
EXCHANGE_COEFFICIENT = 1e-12
#: Fraction of the distance to the nearest row that one Newton step may travel.
FACET_NEWTON_DAMPING = 0.9
#: Newton decrement below which the analytic-centre iteration stops.
FACET_NEWTON_DECREMENT = 1e-6


@dataclass(frozen=True)
class SolverSettings:
    """Limits and options of :func:`services.explicit.solve`.

    Attributes
    ----------
    max_regions:
        Abort with :class:`RegionLimitExceeded` once more critical regions than this are found.
    time_limit:
        Abort with :class:`TimeLimitExceeded` after this many seconds of exploration.
    progress_every:
        Call the progress callback after every this many regions.
    processes:
        1, or 2 to build in a second process the regions the exploration is likely to build next
        (``services.explicit.prefetch``). Either gives the same partition on every run; the two start
        some facet LPs from other points, so their facet points and centres differ, and a region whose
        Chebyshev radius lies within the LPs' accuracy of ``RADIUS_TOL`` can be found by one and not
        the other (MPQP1 #28: 81 479 regions with one process, 81 480 with two).
    """

    max_regions: int = 100_000
    time_limit: float = 600.0
    progress_every: int = 25
    processes: int = 1

    def __post_init__(self) -> None:
        if self.processes not in (1, 2):
            raise ValueError(f"processes must be 1 or 2, got {self.processes}")


#: Regions found before the prefetch's process starts (processes=2): forking costs ~50 ms, more than
#: small problems take (MPQP1: 59 problems under 0.2 s took 2.4 s alone, 5.4 s with it from the start).
PREFETCH_AFTER_REGIONS = 2000

#: Distance (scaled units) within which a region vertex counts as lying on a split hyperplane of the
#: search tree; a region with vertices beyond it on both sides is cut in two.
TREE_VERTEX_TOL = 1e-9
#: A region cut by a split hyperplane whose part on one side reaches less deep than this (scaled units)
#: is settled by a Chebyshev LP; deeper parts have an interior point by construction and skip the LP.
TREE_CLIP_LP_DEPTH = 1e-6
#: Eigenvalue of the Gram matrix of the tight unit rows shared by two degenerate vertices (more than nθ
#: tight rows) above which a direction counts as constrained; two such vertices whose shared rows have
#: rank nθ − 1 by this test span an edge. Just above the rounding of dependent rows' eigenvalues
#: (~1e-16), so that rows at angles down to ~1e-7 count as independent (1e-12 lost MPQP1 #12's edges).
TREE_EDGE_RANK_TOL = 1e-14
#: A clipped piece is enumerated afresh by Qhull once its points outnumber this multiple of its vertex
#: count at the last enumeration (boundary points that are no vertices accumulate on ill-conditioned pieces).
TREE_REENUMERATE_GROWTH = 2.0
#: Facet hyperplanes (unit normals, scaled units) whose coefficients agree to this are one split candidate.
TREE_PLANE_TOL = 1e-9
#: Slack of the feasible-set test in C exported in single precision (scaled units): float rounding of θ
#: and of the row data is ~1e-7 relative, so MEMBERSHIP_TOL would reject points on the boundary.
C_FLOAT_MEMBERSHIP_TOL = 1e-5
#: Distance (scaled units) within which a vertex of a leaf's pieces makes a row of F relevant to the
#: leaf; generous on purpose, since testing a row too many is harmless and one too few is not.
TREE_FEASIBLE_ROW_TOL = 1e-6
#: Chebyshev radius (scaled units) up to which the intersection of two regions of different laws, found
#: where no facet splits a cell, is taken for the solver's rounding of a shared facet, and located to
#: one of them; a larger one is an error.
TREE_OVERLAP_RADIUS = 1e-4
#: Generated Python evaluator: a hyperplane term whose reach over the parameter box is below this
#: fraction of the row's total reach is left out, as the solver's rounding of an exact zero (EMPSC
#: N_p = 8: 2012 such terms, all below 2e-16, while the smallest real term reaches 3e-6).
EVAL_DROP_TOL = 1e-12
#: Generated Python evaluator: rows of F that differ by at most this over the box (scaled units, well
#: below MEMBERSHIP_TOL) are first tested as one row, and exactly only when that test fails.
EVAL_GROUP_TOL = 1e-10
