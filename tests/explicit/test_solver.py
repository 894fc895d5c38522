"""Known answers, limits, progress and the law file of the exact mp-QP solver."""

from __future__ import annotations

import gc
import json
import threading

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from services.explicit import (
    MPQP,
    ExplicitLaw,
    InfeasibleProblemError,
    InvalidProblemError,
    RegionLimitExceeded,
    SolverSettings,
    TimeLimitExceeded,
    solve,
)
from services.explicit._settings import EXCHANGE_COEFFICIENT
from services.explicit.solver import _leaving_rows
from tests.explicit.oracle import kkt_residual


def saturation_problem() -> MPQP:
    """min (z − θ)² s.t. −1 ≤ z ≤ 1 over θ ∈ [−3, 3]: z* = sat(θ), three regions."""
    return MPQP([[2.0]], [0.0], [[-2.0]], [[1.0], [-1.0]], [1.0, 1.0], [[0.0], [0.0]], [-3.0], [3.0])


def projection_problem() -> MPQP:
    """z* = projection of θ ∈ [−2, 2]² onto the box [−1, 1]²: nine regions, nine laws."""
    eye = np.eye(2)
    return MPQP(2 * eye, np.zeros(2), -2 * eye, np.vstack([eye, -eye]), np.ones(4), np.zeros((4, 2)),
                [-2.0, -2.0], [2.0, 2.0])


def test_saturation_known_answer() -> None:
    law = solve(saturation_problem())
    assert law.n_regions == 3
    thetas = np.linspace(-3, 3, 61)[:, None]
    np.testing.assert_allclose(law.evaluate(thetas)[:, 0], np.clip(thetas[:, 0], -1, 1), atol=1e-12)
    for theta in thetas:
        np.testing.assert_allclose(law(theta), np.clip(theta, -1, 1), atol=1e-12)
    assert law([3.5]) is None
    assert np.isnan(law.evaluate(np.array([[-3.5]]))).all()


def test_projection_regions_laws_and_value_function() -> None:
    problem = projection_problem()
    law = solve(problem)
    assert law.n_regions == 9 and law.n_laws == 9
    rng = np.random.default_rng(3)
    for theta in rng.uniform(-2, 2, (200, 2)):
        z = np.clip(theta, -1, 1)
        np.testing.assert_allclose(law(theta), z, atol=1e-12)
        region = law.regions[law.locate_region(theta)]
        value = 0.5 * theta @ region.Q_v @ theta + region.q_v @ theta + region.c_v
        assert value == pytest.approx(problem.objective(z, theta), abs=1e-10)
        lam = region.L @ theta + region.l
        assert np.all(lam >= -1e-10)


def test_outputs_merge_laws() -> None:
    law = solve(projection_problem(), outputs=[0])
    assert law.n_regions == 9 and law.n_laws == 3
    np.testing.assert_allclose(law([1.7, -0.2]), [1.0])


def test_feasible_set_smaller_than_box() -> None:
    # z ≤ θ − 1 and z ≥ −1 need θ ≥ 0: the feasible set is half of the box.
    problem = MPQP([[2.0]], [0.0], [[0.0]], [[1.0], [-1.0]], [-1.0, 1.0], [[1.0], [0.0]], [-2.0], [2.0])
    law = solve(problem)
    assert law([-0.5]) is None
    np.testing.assert_allclose(law([0.5]), [-0.5])


def test_infeasible_problem_is_reported() -> None:
    problem = MPQP([[2.0]], [0.0], [[0.0]], [[1.0], [-1.0]], [-1.0, 0.0], [[0.0], [0.0]], [-1.0], [1.0])
    with pytest.raises(InfeasibleProblemError):
        solve(problem)


def test_limits_name_themselves() -> None:
    with pytest.raises(RegionLimitExceeded, match="max_regions"):
        solve(projection_problem(), settings=SolverSettings(max_regions=2))
    with pytest.raises(TimeLimitExceeded, match="time_limit"):
        solve(projection_problem(), settings=SolverSettings(time_limit=0.0))


def test_progress_reports_regions() -> None:
    seen: list[tuple[int, int]] = []
    solve(projection_problem(), settings=SolverSettings(progress_every=1),
          progress=lambda found, queued: seen.append((found, queued)))
    assert seen and seen[-1] == (9, 0)
    assert [found for found, _ in seen] == sorted(found for found, _ in seen)


def test_the_garbage_collector_is_off_during_a_solve_and_restored_after() -> None:
    during: list[bool] = []
    solve(projection_problem(), settings=SolverSettings(progress_every=1),
          progress=lambda found, queued: during.append(gc.isenabled()))
    assert during and not any(during)
    assert gc.isenabled()
    with pytest.raises(RegionLimitExceeded):
        solve(projection_problem(), settings=SolverSettings(max_regions=2))
    assert gc.isenabled()
    gc.disable()
    try:
        solve(projection_problem())
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_overlapping_solves_in_threads_leave_the_collector_as_it_was() -> None:
    """The solve that started first ends first: the collector stays off until the other ends too."""
    inside = [threading.Event(), threading.Event()]
    release = [threading.Event(), threading.Event()]

    def run(k: int) -> None:
        def progress(found: int, queued: int) -> None:
            inside[k].set()
            assert release[k].wait(timeout=30)
        solve(projection_problem(), settings=SolverSettings(progress_every=100), progress=progress)

    threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    try:
        for k, thread in enumerate(threads):
            thread.start()
            assert inside[k].wait(timeout=30)
        release[0].set()
        threads[0].join(timeout=30)
        assert not threads[0].is_alive()
        assert not gc.isenabled()
    finally:
        for event in release:
            event.set()
        for thread in threads:
            thread.join(timeout=30)
    assert gc.isenabled()


def test_bad_outputs_rejected() -> None:
    with pytest.raises(InvalidProblemError, match="outputs"):
        solve(saturation_problem(), outputs=[1])


def test_law_file_round_trip() -> None:
    law = solve(projection_problem(), outputs=[1])
    text = json.dumps(law.to_dict())
    loaded = ExplicitLaw.from_dict(json.loads(text))
    thetas = np.random.default_rng(0).uniform(-2.5, 2.5, (500, 2))
    np.testing.assert_array_equal(loaded.evaluate(thetas), law.evaluate(thetas))
    assert loaded.n_regions == law.n_regions and loaded.depth == law.depth


@pytest.mark.parametrize(
    "change, message",
    [
        ({"H": [[1.0, 0.0], [0.0, -1.0]]}, "positive definite"),
        ({"f": [0.0]}, "f must have length 2"),
        ({"B": np.zeros((3, 1))}, "B must have shape"),
        ({"theta_max": [-3.0]}, "theta_max must exceed"),
        ({"H": [[1.0, 0.5], [0.0, 1.0]]}, "symmetric"),
        ({"b": [1.0, np.nan, 1.0, 1.0]}, "non-finite"),
    ],
)
def test_bad_problems_rejected_up_front(change: dict, message: str) -> None:
    data = dict(H=np.eye(2), f=np.zeros(2), F=np.zeros((2, 1)), A=np.vstack([np.eye(2), -np.eye(2)]),
                b=np.ones(4), B=np.zeros((4, 1)), theta_min=[-1.0], theta_max=[1.0])
    data.update(change)
    with pytest.raises(InvalidProblemError, match=message):
        MPQP(**data)


def _mpqp1_problem(number: int) -> MPQP:
    """Problem ``number`` (1-based) of the shared MPQP1 set; the test is skipped when the set is absent."""
    from tests.benchmarks.mpqp1 import MPQP1_PATH, load_mpqp1

    if not MPQP1_PATH.exists():
        pytest.skip(f"benchmark data not found at {MPQP1_PATH}")
    return load_mpqp1()[number - 1].problem


def test_feasible_set_keeps_only_supporting_facets() -> None:
    """MPQP1 #12 (rows scaled to 1e7): every parameter that admits a feasible z lies in 𝓕."""
    from services.explicit.online import is_feasible

    problem = _mpqp1_problem(12)
    law = solve(problem)
    rng = np.random.default_rng(5)
    thetas = rng.uniform(problem.theta_min, problem.theta_max, (200, problem.ntheta))
    feasible = np.array([is_feasible(problem, theta) for theta in thetas])
    in_F = np.all(thetas @ law.A_F.T <= law.b_F + 1e-8, axis=1)
    in_region = np.array([law.locate_region(theta) is not None for theta in thetas])
    assert feasible.sum() > 50
    np.testing.assert_array_equal(in_F, feasible)
    np.testing.assert_array_equal(in_region, feasible)


def test_sliver_along_the_feasible_set_is_found() -> None:
    """MPQP1 #50: the region of 𝒜 = {5, 8} is a triangle 7e-4 wide (scaled) with two sides on ∂𝓕. The step
    from its only neighbour's facet point, near a corner, passes it and leaves 𝓕; the facet must not be
    taken for a side of 𝓕. ppopt finds the same 18 regions."""
    problem = _mpqp1_problem(50)
    law = solve(problem)
    assert law.n_regions == 18
    sliver = [r for r in law.regions if r.active_set == (5, 8)]
    assert len(sliver) == 1
    centre = sliver[0].center
    assert kkt_residual(problem, centre, law(centre)) < 1e-9


@pytest.mark.parametrize("ntheta", [2, 5, 8])
def test_facets_by_ascent_give_the_polytope(ntheta: int) -> None:
    """The compiled facet ascent against LPs: the facet rows alone define the same polytope, every
    dropped row is redundant by LP, and each facet point lies on its row strictly inside the others.
    A row repeated from another source (the same hyperplane) must keep exactly one of the two."""
    from services.explicit import polytope

    rng = np.random.default_rng(ntheta)
    for _ in range(20):
        normals = rng.standard_normal((6 * ntheta, ntheta))
        A = np.vstack([np.eye(ntheta), -np.eye(ntheta), normals / np.linalg.norm(normals, axis=1)[:, None]])
        b = np.r_[np.ones(2 * ntheta), rng.uniform(0.2, 1.5, normals.shape[0])]
        facet = max(f.row for f in polytope.facets(A, b))
        A, b = np.vstack([A, A[facet]]), np.r_[b, b[facet]]  # one facet's hyperplane twice
        A[[facet, -2]], b[[facet, -2]] = A[[-2, facet]], b[[-2, facet]]  # the copies are the last two rows
        centre, radius = polytope.chebyshev(A, b)
        assert radius > 1e-3
        rows, points = polytope.facets_by_ascent(A, b, centre)
        assert not ({A.shape[0] - 2, A.shape[0] - 1} <= set(rows.tolist()))
        reference = {f.row for f in polytope.facets(A, b)}
        # the LP finds both copies of the repeated facet; the ascent one of them
        assert {A.shape[0] - 2, A.shape[0] - 1} <= reference
        assert reference - set(rows.tolist()) in ({A.shape[0] - 2}, {A.shape[0] - 1})
        for i in np.setdiff1d(np.arange(A.shape[0]), rows):
            # a negative Chebyshev radius: no point of the facet rows' polytope has a_iᵀθ ≥ b_i + 1e-7
            _, depth = polytope.chebyshev(np.vstack([A[rows], -A[i]]), np.r_[b[rows], -b[i] - 1e-7])
            assert depth < 0, f"row {i} cuts the polytope of the facet rows"
        for i, point in zip(rows, points, strict=True):
            slack = b - A @ point
            assert abs(slack[i]) < 1e-12
            others = np.delete(slack, [i, A.shape[0] - 1 if i == A.shape[0] - 2 else A.shape[0] - 2])
            assert others.min() > 0


def test_feasibility_certificates_agree_with_the_lp() -> None:
    """Verdicts from remembered Farkas certificates equal the feasibility LP's at every point."""
    from services.explicit.online import FeasibilityTest, is_feasible

    # z ≤ θ₁ − 1, z ≥ −1, z ≤ 1 − θ₂: feasible for θ₁ ≥ 0 and θ₂ ≤ 2, a quarter of the box [−3, 3]².
    problem = MPQP([[2.0]], [0.0], [[0.0, 0.0]], [[1.0], [-1.0], [1.0]], [-1.0, 1.0, 1.0],
                   [[1.0, 0.0], [0.0, 0.0], [0.0, -1.0]], [-3.0, -3.0], [3.0, 3.0])
    test = FeasibilityTest(problem)
    thetas = np.random.default_rng(2).uniform(-3, 3, (300, 2))
    verdicts = np.array([test(theta) for theta in thetas])
    np.testing.assert_array_equal(verdicts, [is_feasible(problem, theta) for theta in thetas])
    assert 0 < verdicts.sum() < thetas.shape[0]
    assert test._certificates.shape[0] < 10  # most infeasible verdicts came from a certificate


@given(st.integers(1, 12), st.integers(1, 4), st.integers(1, 6), st.integers(0, 2**32 - 1))
@settings(max_examples=60, deadline=None)
def test_unique_rows_keeps_the_tightest_of_each_normal(distinct: int, copies: int, ntheta: int,
                                                       seed: int) -> None:
    """Against a pairwise oracle: a row stays unless another row has the same normal and a smaller b
    (or the same b and a smaller index)."""
    from services.explicit import polytope

    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(distinct, ntheta))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    A = normals[rng.integers(0, distinct, distinct * copies)]
    b = rng.integers(-3, 3, A.shape[0]).astype(float)
    expected = [i for i in range(b.size)
                if not any(np.array_equal(A[j], A[i]) and (b[j], j) < (b[i], i) for j in range(b.size))]
    np.testing.assert_array_equal(polytope.unique_rows(A, b), expected)


@given(st.integers(1, 10), st.integers(1, 3), st.integers(1, 6), st.integers(0, 2**32 - 1))
@settings(max_examples=60, deadline=None)
def test_region_facets_match_normalise_unique_rows_and_the_facet_lps(distinct: int, copies: int, ntheta: int,
                                                                     seed: int) -> None:
    """The compiled pass that builds a region, against the numpy and LP paths it replaces: its rows are
    facets of the stacked system after normalise and unique_rows (the same rows, constant rows dropped),
    exactly those that the facet LPs find among the rows the box does not imply, each with a point on
    its row inside the others; its centre lies at least its radius inside every row. An inconsistent
    constant row gives None, and without an interior point the Chebyshev LP gives the same facets."""
    from services.explicit import polytope

    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(distinct, ntheta))
    # copies of a row at positive scales and a zero row: normalisation must make the copies one normal
    A = normals[rng.integers(0, distinct, distinct * copies)] * rng.uniform(0.5, 2.0, (distinct * copies, 1))
    A = np.vstack([A, np.zeros((1, ntheta))])
    b = np.r_[rng.uniform(0.5, 2.0, A.shape[0] - 1), 0.0]
    P, p, _ = polytope.normalise(np.vstack([np.eye(ntheta), -np.eye(ntheta)]), np.ones(2 * ntheta))
    stacked_A, stacked_b, _ = polytope.normalise(np.vstack([A, P]), np.r_[b, p])
    unique = polytope.unique_rows(stacked_A, stacked_b)
    live = np.flatnonzero(np.linalg.norm(np.vstack([A, P]), axis=1) >= 1e-12)
    A_u, b_u = stacked_A[unique], stacked_b[unique]
    reachable = np.flatnonzero(np.abs(A_u).sum(axis=1) > b_u - 1e-12)
    expected = reachable[[f.row for f in polytope.facets(A_u[reachable], b_u[reachable])]]
    rows, A_f, b_f, points, centre, radius = polytope.region_facets(A, b, P, p, np.zeros(ntheta), 1e-8)
    np.testing.assert_array_equal(rows, live[unique][expected])
    np.testing.assert_array_equal(A_f, A_u[expected])
    np.testing.assert_array_equal(b_f, b_u[expected])
    for i, point in enumerate(points):
        slack = b_u - A_u @ point
        assert abs(b_f[i] - A_f[i] @ point) < 1e-12
        assert np.delete(slack, expected[i]).min() > 0
    assert radius > 0 and np.all(b_u - A_u @ centre >= radius - 1e-12)
    assert polytope.region_facets(A, np.r_[b[:-1], -1.0], P, p, None, 1e-8) is None
    without_interior = polytope.region_facets(A, b, P, p, None, 1e-8)
    np.testing.assert_array_equal(without_interior[0], rows)


def test_feasible_set_keeps_a_boundary_facet_at_the_support_of_the_feasible_set() -> None:
    """A facet recorded slightly inside 𝓕 is kept at 𝓕's support (cutting off no feasible θ); one that
    cuts 𝓕 by more than the slack is dropped. 𝓕 is θ₁ ≥ 0, θ₂ ≤ 2 in the box [−3, 3]²."""
    from services.explicit._settings import SolverSettings
    from services.explicit.solver import _Explorer

    problem = MPQP([[2.0]], [0.0], [[0.0, 0.0]], [[1.0], [-1.0], [1.0]], [-1.0, 1.0, 1.0],
                   [[1.0, 0.0], [0.0, 0.0], [0.0, -1.0]], [-3.0, -3.0], [3.0, 3.0])
    scaled, _, _ = problem.scaled()
    explorer = _Explorer(scaled, SolverSettings(), None)
    explorer.boundary = [(np.array([-1.0, 0.0]), -1e-7), (np.array([0.0, 1.0]), 0.2)]
    A, b = explorer.feasible_set()
    # s = θ / 3: θ₁ ≥ 0 is −s₁ ≤ 0, recorded 1e-7 inside. θ₂ ≤ 2 is s₂ ≤ 2/3, recorded at 0.2, deep
    # inside: dropped, and the box's s₂ ≤ 1 stays. The box's −s₁ ≤ 1 gives way to the tighter −s₁ ≤ 0.
    rows = {tuple(a): offset for a, offset in zip(A.tolist(), b.tolist(), strict=True)}
    assert rows.keys() == {(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)}
    assert abs(rows[(-1.0, 0.0)]) < 1e-9
    assert rows[(0.0, 1.0)] == rows[(1.0, 0.0)] == rows[(0.0, -1.0)] == 1.0


def test_a_facet_on_a_found_side_of_the_feasible_set_needs_no_crossing() -> None:
    """Once the support h(a) = max aᵀs over 𝓕 of a side's normal is known, a facet with that normal is
    a side of 𝓕 exactly when its offset is h(a) (to RADIUS_TOL): 𝓕 is convex. 𝓕 as above, in s = θ / 3:
    −s₁ ≤ 0 is a side, −s₁ ≤ −0.5 (a facet inside 𝓕) is not, and a normal never met decides nothing."""
    from services.explicit._settings import RADIUS_TOL, SolverSettings
    from services.explicit.solver import _Explorer

    problem = MPQP([[2.0]], [0.0], [[0.0, 0.0]], [[1.0], [-1.0], [1.0]], [-1.0, 1.0, 1.0],
                   [[1.0, 0.0], [0.0, 0.0], [0.0, -1.0]], [-3.0, -3.0], [3.0, 3.0])
    scaled, _, _ = problem.scaled()
    explorer = _Explorer(scaled, SolverSettings(), None)
    side = np.array([-1.0, 0.0])
    assert not explorer._on_boundary(side, 0.0)
    assert abs(explorer._support_value(side)) < 1e-9
    assert abs(explorer._support_value(np.array([0.0, 1.0])) - 2.0 / 3.0) < 1e-9
    assert explorer._on_boundary(side, 0.0)
    assert explorer._on_boundary(side, 0.5 * RADIUS_TOL)
    assert not explorer._on_boundary(side, -0.5)
    assert not explorer._on_boundary(np.array([0.6, 0.8]), 0.0)


@given(st.integers(2, 6), st.integers(1, 12), st.integers(0, 2**32 - 1))
@settings(max_examples=60, deadline=None, derandomize=True)
def test_one_lp_model_for_many_costs_matches_a_fresh_interior_point_solve(n: int, costs: int,
                                                                           seed: int) -> None:
    """FixedPolytopeLP (one HiGHS model, only the cost changing, simplex warm starts) against scipy's
    interior-point HiGHS solving each LP afresh: the same optimal value, or both unbounded."""
    from scipy.optimize import linprog as scipy_linprog

    from services.explicit._lp import FixedPolytopeLP

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3 * n, n))
    b = rng.uniform(0.1, 1.0, 3 * n)  # y = 0 strictly inside
    lp = FixedPolytopeLP(A, b)
    for _ in range(costs):
        cost = rng.normal(size=n)
        ours = lp(cost)
        fresh = scipy_linprog(cost, A_ub=A, b_ub=b, bounds=[(None, None)] * n, method="highs-ipm")
        if fresh.status == 3:
            assert ours is None
            continue
        assert fresh.status == 0 and ours is not None
        assert np.all(A @ ours <= b + 1e-7)
        assert abs(cost @ ours - fresh.fun) <= 1e-7 * max(1.0, abs(fresh.fun))


@given(st.integers(1, 8), st.integers(0, 8), st.floats(-14, 0), st.integers(0, 2**32 - 1))
@settings(max_examples=300, deadline=None)
def test_the_licq_screen_agrees_with_the_singular_values(n: int, k: int, log_gap: float, seed: int) -> None:
    """The compiled LICQ test, which skips the SVD when Gram–Schmidt bounds settle it, against the
    criterion on numpy's singular values (σ_min > LICQ_TOL · max(σ_max, 1)), on rows whose smallest
    singular value is set anywhere from 1e-14 to 1 of the largest, at random scales."""
    from services.explicit._settings import LICQ_TOL
    from services.explicit.active_set import _independent_rows

    k = min(k, n) or 1
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.standard_normal((k, k)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    singular = np.geomspace(1.0, 10.0**log_gap, k) * 10.0 ** rng.uniform(-3, 3)
    rows = (U * singular) @ V[:k]
    A = np.vstack([rng.standard_normal((3, n)), rows])
    idx = np.arange(3, 3 + k, dtype=np.int64)
    sigma = np.linalg.svd(A[idx], compute_uv=False)
    expected = sigma[-1] > LICQ_TOL * max(sigma[0], 1.0)
    margin = abs(np.log10(sigma[-1] / (LICQ_TOL * max(sigma[0], 1.0))))
    if margin > 1e-6:  # numpy's and LAPACK-in-numba's SVD may round a case on the threshold apart
        assert _independent_rows(A, idx, LICQ_TOL) == expected


@given(st.integers(1, 60), st.integers(1, 4), st.integers(1, 3), st.integers(0, 2**32 - 1))
@settings(max_examples=100, deadline=None)
def test_merge_laws_matches_the_pairwise_grouping(laws: int, outputs: int, ntheta: int, seed: int) -> None:
    """merge_laws against comparing each law with every earlier representative: the nearest within
    LAW_MERGE_TOL · scale (max-abs distance, the first on a tie) or a new representative. Copies are
    offset by fractions and multiples of the tolerance, so that some fall just inside it and some just
    outside."""
    from services.explicit._settings import LAW_MERGE_TOL
    from services.explicit.law import merge_laws

    rng = np.random.default_rng(seed)
    base = rng.integers(-2, 3, (max(1, laws // 3), outputs * (ntheta + 1))).astype(float)
    picked = base[rng.integers(0, base.shape[0], laws)]
    stacked = picked + rng.choice([0.0, 0.4, 0.9, 1.1, 2.5], (laws, 1)) * LAW_MERGE_TOL * 2.0 \
        * rng.choice([-1.0, 1.0], picked.shape)
    K = stacked[:, :outputs * ntheta].reshape(laws, outputs, ntheta)
    k = stacked[:, outputs * ntheta:]
    tol = LAW_MERGE_TOL * max(1.0, float(np.abs(stacked).max()))
    representatives: list[int] = []
    expected = []
    for i in range(laws):
        distances = [float(np.abs(stacked[r] - stacked[i]).max()) for r in representatives]
        if distances and min(distances) <= tol:
            expected.append(int(np.argmin(distances)))
        else:
            expected.append(len(representatives))
            representatives.append(i)
    laws_K, laws_k, law_of_region = merge_laws(K, k)
    np.testing.assert_array_equal(law_of_region, expected)
    np.testing.assert_array_equal(laws_K, K[representatives])
    np.testing.assert_array_equal(laws_k, k[representatives])


@given(st.integers(1, 4), st.integers(2, 12), st.integers(1, 3), st.integers(0, 2**32 - 1))
@settings(max_examples=100, deadline=None)
def test_compiled_certificate_check_matches_the_farkas_bound(nz: int, m: int, ntheta: int, seed: int) -> None:
    """FeasibilityTest.proves_infeasible (compiled) against the bound written out in numpy: w ≥ 0, w ≠ 0,
    |wᵀA| ≤ 1e-12 · Σ w_i max_j |A_ij|, then −wᵀ(b + Bθ) / Σ w_i |(A_i, b_i + B_iθ)| > FEASIBILITY_TOL.
    Candidates are exact null vectors of Aᵀ made non-negative where they can be, random vectors
    (mostly no certificate) and vectors with a negative entry."""
    from services.explicit._settings import FEASIBILITY_TOL
    from services.explicit.online import FeasibilityTest

    rng = np.random.default_rng(seed)
    # rows in ± pairs, so that w = (1, 1) on a pair is an exact certificate: (a) + (−a) = 0
    half = rng.standard_normal((max(1, m // 2), nz))
    A = np.vstack([half, -half])
    problem = MPQP(np.eye(nz), np.zeros(nz), np.zeros((nz, ntheta)), A, rng.normal(size=A.shape[0]),
                   rng.normal(size=(A.shape[0], ntheta)), -np.ones(ntheta), np.ones(ntheta))
    test = FeasibilityTest(problem)
    k = half.shape[0]
    for _ in range(20):
        pair = rng.integers(0, k)
        candidates = [np.zeros(A.shape[0]), rng.uniform(0, 1, A.shape[0]), rng.normal(size=A.shape[0])]
        candidates[0][[pair, pair + k]] = rng.uniform(0.1, 2.0)
        theta = rng.uniform(-1, 1, ntheta)
        for w in candidates:
            rhs = problem.b + problem.B @ theta
            valid = (np.all(w >= 0) and w.any() and np.abs(w @ A).max()
                     <= 1e-12 * float(np.abs(w) @ np.abs(A).max(axis=1)))
            scale = np.sqrt(np.sum(A**2, axis=1) + rhs**2)
            bound = -(w @ rhs) / (w @ np.where(scale > 0, scale, 1.0)) if valid else -np.inf
            if abs(bound - FEASIBILITY_TOL) > 1e-12:  # the two summation orders may round a tie apart
                assert test.proves_infeasible(w, theta) == (bound > FEASIBILITY_TOL)


@given(st.integers(1, 4), st.integers(1, 3), st.integers(0, 2**32 - 1))
@settings(max_examples=80, deadline=None)
def test_the_predicted_exchange_is_the_one_optimal_active_set_across_the_facet(
        nz: int, facets: int, seed: int) -> None:
    """Each of ``facets`` rows i enters a full active set 𝒜 (|𝒜| = n_z) at a point z* where it is just
    active with a zero multiplier. With row i alone added and tightened by t, the QP's optimum has
    active set 𝒜 ∪ {i} ∖ {j}: of the n_z candidates, solved exactly by their KKT systems, the one whose
    z is feasible and multipliers non-negative must be the j that the ratio test of ``_leaving_rows``
    predicts for row i, all the rows being predicted in one call."""
    rng = np.random.default_rng(seed)
    rows = rng.normal(size=(nz + facets, nz))
    assume(np.linalg.cond(rows[:nz]) < 1e3)
    root = rng.normal(size=(nz, nz))
    H = root @ root.T + nz * np.eye(nz)
    z_star = rng.normal(size=nz)
    multipliers = rng.uniform(0.5, 2.0, nz)
    f = -H @ z_star - rows[:nz].T @ multipliers
    gram = rows @ np.linalg.solve(H, rows.T)
    leaving = _leaving_rows(gram, np.arange(nz, dtype=np.int64), np.arange(facets, dtype=np.int64),
                            np.arange(nz, nz + facets, dtype=np.int64), np.zeros((nz, 1)), multipliers,
                            np.zeros((facets, 1)), EXCHANGE_COEFFICIENT)
    for q in range(facets):
        system = rows[list(range(nz)) + [nz + q]]
        bounds = system @ z_star - np.r_[np.zeros(nz), 1e-6]
        optimal = []
        for k in range(nz):
            working = [r for r in range(nz + 1) if r != k]
            kkt = np.block([[H, system[working].T], [system[working], np.zeros((nz, nz))]])
            solution = np.linalg.solve(kkt, np.r_[-f, bounds[working]])
            z, duals = solution[:nz], solution[nz:]
            if np.all(system @ z <= bounds + 1e-9) and np.all(duals >= -1e-9):
                optimal.append(k)
        assert optimal == ([leaving[q]] if leaving[q] >= 0 else []), (q, optimal, leaving)


@given(st.integers(1, 40), st.integers(1, 6), st.integers(0, 2**32 - 1), st.booleans())
@settings(max_examples=100, deadline=None)
def test_the_region_scan_finds_the_first_tight_container_else_the_first_loose_one(
        regions: int, ntheta: int, seed: int, loose_given: bool) -> None:
    """The row store's scan against testing each region's rows in full with numpy: the first region
    that s violates by at most ``tol``, else (given ``loose``) the first by at most ``loose``, else
    None. Offsets are set so that s violates each region's rows by 0, a fraction of tol, between tol
    and loose, or more."""
    from services.explicit.solver import _RowStore

    rng = np.random.default_rng(seed)
    tol, loose = 1e-8, 1e-4
    s = rng.uniform(-1, 1, ntheta)
    store = _RowStore(ntheta)
    worst = []
    for _ in range(regions):
        rows = int(rng.integers(1, 12))
        A = rng.normal(size=(rows, ntheta))
        # Each row's violation at s: most well inside, one or two picked from the classes (two, so that
        # a row between tol and loose may come before one beyond loose).
        violation = -rng.uniform(0.1, 1.0, rows)
        picked = rng.integers(rows, size=int(rng.integers(1, 3)))
        violation[picked] = rng.choice([0.0, 0.5 * tol, 10 * tol, 0.5 * loose, 2 * loose, 1.0], picked.size)
        b = A @ s - violation
        store.append(A, b, np.zeros((rows, ntheta)), np.empty(0, np.int64), rows, np.arange(rows))
        worst.append(float(np.max(A @ s - b)))
    tight = [r for r, w in enumerate(worst) if w <= tol]
    near = [r for r, w in enumerate(worst) if w <= loose]
    expected = tight[0] if tight else (near[0] if near and loose_given else None)
    assert store.first_containing(s, tol, loose if loose_given else None) == expected
    # With no region within the tight tolerance, the loose answer alone.
    assert store.first_containing(s, -2.0, loose) == (near[0] if near else None)


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 12), st.integers(0, 2**32 - 1), st.booleans())
def test_the_support_ascent_meets_the_lp_optimum(n: int, seed: int, on_boundary: bool) -> None:
    """polytope.support_by_ascent against HiGHS on random bounded polytopes {G x ≤ g} (unit rows), from an
    interior start or, as the exploration starts it, a point on the boundary (the optimum of another
    objective): it must decide these well-conditioned LPs, and then equal HiGHS's optimum."""
    from services.explicit import polytope
    from services.explicit._lp import linprog

    rng = np.random.default_rng(seed)
    normals = rng.standard_normal((4 * n, n))
    G = np.vstack([np.eye(n), -np.eye(n), normals])
    g = np.r_[np.ones(2 * n), rng.uniform(0.3, 2.0, normals.shape[0]) * np.linalg.norm(normals, axis=1)]
    G, g, _ = polytope.normalise(G, g)
    free = np.full(n, np.inf)
    start = np.zeros(n)
    if on_boundary:
        start = linprog(rng.standard_normal(n), G, g, -free, free)
        assert start is not None
    c = rng.standard_normal(n)
    c /= np.linalg.norm(c)
    decided, h = polytope.support_by_ascent(G, g, c, start)
    x = linprog(-c, G, g, -free, free)
    assert x is not None and decided
    assert abs(h - c @ x) <= 1e-7 * max(1.0, abs(h))
    assert h >= c @ start - 1e-12
