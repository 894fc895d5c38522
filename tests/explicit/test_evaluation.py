"""The single-point fast path (``law.point``, ``law(θ)``) and the batch path (``law.evaluate``) against
each other and against a brute-force search over the critical regions.

The points are uniform in the parameter box and beyond it (many outside F), on region facets (where a
ray from a region's centre leaves it), in a band of ±2·MEMBERSHIP_TOL around F's boundary, and not
finite. Distances are in scaled units (the box mapped to [-1, 1]^nθ), where F's rows have unit norm.
"""

from __future__ import annotations

import itertools
import math
import struct
import tracemalloc

import numpy as np
import pytest

from services.control.empsc import APPLIED_OUTPUTS, build_empsc_problem
from services.explicit import ExplicitLaw, solve
from services.explicit import codegen as codegen_module
from services.explicit._settings import MEMBERSHIP_TOL
from services.explicit.codegen import FeasibleSetTest, python_evaluator, python_source
from services.explicit.tree import _affine, build_tree
from tests.explicit.test_tree import random_mpqp

#: Uniform points per law, in the box and in the box enlarged by BEYOND.
N_POINTS = 3000
BEYOND = 1.1
#: Rays cast from each region's centre; the exits are points on the region's facets.
RAYS_PER_REGION = 6
#: Box points projected onto each row of F for the band around its boundary.
BAND_POINTS_PER_ROW = 200
#: A region "contains" a point when its largest scaled slack is at most this.
REGION_TOL = 1e-9
#: Most bytes a call may hold at once beyond what it started with: its result (a tuple or a small
#: ndarray, and the floats in it). A copy of θ, an array temporary or a leak over 300 calls would
#: exceed it.
CALL_BYTES = 256
#: Outputs agree to this, relative to the largest |u| at the points (rounding of the two summation
#: orders, and the neighbour's law on a facet, which agrees there by continuity).
VALUE_TOL = 1e-10

LAWS = {
    # N_p = 4: the solver's F repeats the facet u_c1 ≤ u_c2, so the grouped test of F is exercised.
    "empsc-4": lambda: solve(build_empsc_problem(N_p=4), outputs=list(APPLIED_OUTPUTS)),
    "random-0": lambda: solve(random_mpqp(0), outputs=[0]),
    "random-3": lambda: solve(random_mpqp(3), outputs=[0, 1]),
}


@pytest.fixture(scope="module", params=sorted(LAWS))
def law(request) -> ExplicitLaw:
    return LAWS[request.param]()


def half_width(law: ExplicitLaw) -> np.ndarray:
    return 0.5 * (law.problem.theta_max - law.problem.theta_min)


def region_slack(law: ExplicitLaw, thetas: np.ndarray) -> np.ndarray:
    """(k, n_regions): the largest scaled slack of each region's rows at each point."""
    d = half_width(law)
    slack = np.empty((thetas.shape[0], law.n_regions))
    for i, r in enumerate(law.regions):
        norms = np.linalg.norm(r.A_r * d, axis=1)
        slack[:, i] = ((thetas @ r.A_r.T - r.b_r) / norms).max(axis=1)
    return slack


def F_slack(law: ExplicitLaw, thetas: np.ndarray) -> np.ndarray:
    """Largest slack of F's rows (unit norm in scaled units) at each point."""
    return (thetas @ law.A_F.T - law.b_F).max(axis=1)


def facet_points(law: ExplicitLaw, seed: int) -> np.ndarray:
    """Where rays from each region's Chebyshev centre leave the region: points on its facets."""
    rng = np.random.default_rng(seed)
    points = []
    for r in law.regions:
        directions = rng.normal(size=(RAYS_PER_REGION, law.problem.ntheta)) * half_width(law)
        rate = directions @ r.A_r.T
        with np.errstate(divide="ignore"):
            steps = np.where(rate > 0, (r.b_r - r.A_r @ r.center) / rate, np.inf)
        points.append(r.center + steps.min(axis=1)[:, None] * directions)
    return np.vstack(points)


def band_points(law: ExplicitLaw, seed: int) -> np.ndarray:
    """Points whose F slack is spread over [-2, 2]·MEMBERSHIP_TOL: box points projected onto each row
    of F, kept where that puts them on F's boundary, and moved off it along the row's normal."""
    p = law.problem
    rng = np.random.default_rng(seed)
    points = []
    for a, b in zip(law.A_F, law.b_F, strict=True):
        theta = rng.uniform(p.theta_min, p.theta_max, (BAND_POINTS_PER_ROW, p.ntheta))
        step = a / (a @ a)
        theta -= (theta @ a - b)[:, None] * step
        theta = theta[np.abs(F_slack(law, theta)) <= REGION_TOL]
        shift = rng.uniform(-2 * MEMBERSHIP_TOL, 2 * MEMBERSHIP_TOL, theta.shape[0])
        points.append(theta + shift[:, None] * step)
    points = np.vstack(points)
    assert points.shape[0] >= law.A_F.shape[0] * BAND_POINTS_PER_ROW // 4
    return points


def sample(law: ExplicitLaw, seed: int) -> np.ndarray:
    p = law.problem
    rng = np.random.default_rng(seed)
    centre, half = 0.5 * (p.theta_max + p.theta_min), half_width(law)
    return np.vstack([
        rng.uniform(p.theta_min, p.theta_max, (N_POINTS, p.ntheta)),
        rng.uniform(centre - BEYOND * half, centre + BEYOND * half, (N_POINTS // 3, p.ntheta)),
        facet_points(law, seed + 1),
        band_points(law, seed + 2),
    ])


def single(law: ExplicitLaw, thetas: np.ndarray, point=None) -> np.ndarray:
    """law.point (or ``point``) at each row, NaN rows where it answers None."""
    nan = [math.nan] * len(law.outputs)
    return np.array([nan if u is None else u for u in map(point or law.point, thetas)])


def test_single_point_and_batch_agree_with_the_feasible_set(law: ExplicitLaw) -> None:
    thetas = sample(law, seed=1)
    batch = law.evaluate(thetas)
    values = single(law, thetas)
    # The decision "θ in F" is the exact test of every row of F, with its slack, in both paths.
    inside = np.all(thetas @ law.A_F.T <= law.b_F + MEMBERSHIP_TOL, axis=1)
    assert 0 < inside.sum() < inside.size
    np.testing.assert_array_equal(~np.isnan(values).any(axis=1), inside)
    np.testing.assert_array_equal(~np.isnan(batch).any(axis=1), inside)
    scale = np.nanmax(np.abs(batch))
    np.testing.assert_allclose(values, batch, rtol=0, atol=VALUE_TOL * scale)


def test_single_point_agrees_with_brute_force_region_search(law: ExplicitLaw) -> None:
    thetas = sample(law, seed=2)
    values = single(law, thetas)
    slack = region_slack(law, thetas)
    containing = slack <= REGION_TOL
    # Outside F by more than its slack: no region, and the fast path says so.
    outside = F_slack(law, thetas) > MEMBERSHIP_TOL
    assert outside.any()
    assert np.all(np.isnan(values[outside]))
    assert not containing[outside].any()
    # In a region (on a facet, in any of the regions that share it): that region's law.
    found = containing.any(axis=1)
    assert found.sum() > thetas.shape[0] // 3
    scale = np.nanmax(np.abs(values))
    outputs = list(law.outputs)
    for theta, value, regions in zip(thetas[found], values[found], containing[found], strict=True):
        expected = np.array([law.regions[r].optimiser(theta)[outputs] for r in np.flatnonzero(regions)])
        assert np.min(np.abs(expected - value).max(axis=1)) <= VALUE_TOL * scale, (theta, value, expected)


def test_every_entry_point_gives_the_same_answer(law: ExplicitLaw) -> None:
    thetas = sample(law, seed=3)[::7]
    for theta in thetas:
        fast = law.point(theta)
        array = law(theta)
        assert fast == law.point(theta.tolist()) == law.point(tuple(theta.tolist()))
        if fast is None:
            assert array is None
        else:
            assert type(fast) is tuple and all(type(u) is float for u in fast)
            assert isinstance(array, np.ndarray) and array.shape == (len(law.outputs),)
            np.testing.assert_array_equal(array, fast)


def test_a_call_allocates_nothing_but_its_result(law: ExplicitLaw) -> None:
    thetas = sample(law, seed=7)[:300]
    for evaluate, points in ((law.point, thetas.tolist()), (law.point, list(thetas)), (law, list(thetas))):
        evaluate(points[0])  # generated and compiled before the measurement
        tracemalloc.start()
        try:
            start = tracemalloc.get_traced_memory()[0]
            for theta in points:
                evaluate(theta)
            held, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        # numpy may keep a freed small buffer in its cache; a leak of a byte a call would show as 300.
        assert held - start <= CALL_BYTES and peak - start <= CALL_BYTES, (held - start, peak - start)


def test_points_that_are_not_finite_or_of_the_wrong_length(law: ExplicitLaw) -> None:
    centre = law.regions[0].center
    for bad in (math.nan, math.inf, -math.inf):
        for i in range(law.problem.ntheta):
            theta = centre.copy()
            theta[i] = bad
            assert law.point(theta) is None and law(theta) is None
            assert np.isnan(law.evaluate(theta[None])).all()
    with pytest.raises(ValueError, match=f"theta must have {law.problem.ntheta} entries, got 2"):
        law(centre[:2])
    with pytest.raises(ValueError):
        law.point(np.append(centre, 0.0))


def test_subtrees_beyond_the_nesting_depth_become_functions(law: ExplicitLaw, monkeypatch) -> None:
    """A tree deeper than the nesting written in one function is split into functions; same answers."""
    assert law.tree.depth > 3
    thetas = sample(law, seed=4)
    bound = law.b_F + MEMBERSHIP_TOL
    nested = python_evaluator(python_source(law.tree, law.laws_K, law.laws_k, law.A_F, bound))
    monkeypatch.setattr(codegen_module, "_NESTED_DEPTH", 3)
    source = python_source(law.tree, law.laws_K, law.laws_k, law.A_F, bound)
    assert "def n" in source
    split = python_evaluator(source)
    np.testing.assert_array_equal(single(law, thetas, split), single(law, thetas, nested))


def test_a_tree_that_tests_the_feasible_set_itself(law: ExplicitLaw) -> None:
    """With build_tree(feasible_set=…), F's general rows are tested below the leaves, not up front."""
    tree = build_tree([r.A_r for r in law.regions], [r.b_r for r in law.regions], law.law_of_region,
                      law.n_laws, centres=[r.center for r in law.regions],
                      feasible_set=(law.A_F, law.b_F + MEMBERSHIP_TOL))
    assert tree.outside == law.n_laws
    feasible = ExplicitLaw(law.problem, law.regions, law.outputs, law.laws_K, law.laws_k,
                           law.law_of_region, law.A_F, law.b_F, tree, law.seconds)
    thetas = sample(law, seed=5)
    # Away from F's boundary (the tree's copies of F's rows are normalised in θ units, so their
    # slack differs from MEMBERSHIP_TOL by rounding), the decisions are those of the exact test.
    clear = np.abs(F_slack(law, thetas) - MEMBERSHIP_TOL) > 1e-12
    thetas = thetas[clear]
    scale = np.nanmax(np.abs(law.evaluate(thetas)))
    np.testing.assert_allclose(feasible.evaluate(thetas), law.evaluate(thetas), rtol=0,
                               atol=VALUE_TOL * scale)
    np.testing.assert_allclose(single(feasible, thetas), law.evaluate(thetas), rtol=0,
                               atol=VALUE_TOL * scale)


def test_repeated_rows_of_F_are_tested_once_and_exactly() -> None:
    """Copies of a row that differ in the last digits (as the solver's F has) are one fast test, and
    the answer is still the exact test of every copy, also within rounding of the slack."""
    rng = np.random.default_rng(6)
    box = np.vstack([np.eye(3), -np.eye(3)])
    row = np.array([1.0, -1.0, 0.5]) / np.linalg.norm([1.0, -1.0, 0.5])
    copies = row + rng.normal(scale=1e-13, size=(8, 3))
    other = np.array([[0.0, 1.0, 1.0]]) / math.sqrt(2.0)
    A = np.vstack([box, copies, other])
    bound = np.concatenate([np.ones(6), rng.normal(scale=1e-13, size=8), [0.5]]) + MEMBERSHIP_TOL
    test = FeasibleSetTest.of(A, bound)
    assert [g.size for g in test.groups] == [8, 1]
    # Points on the plane of the copies, moved off it by up to ±2·MEMBERSHIP_TOL.
    points = rng.uniform(-1, 1, (20_000, 3))
    points -= ((points @ row)[:, None] - rng.uniform(-2, 2, (20_000, 1)) * MEMBERSHIP_TOL) * row
    exact = np.all(points @ A.T <= bound, axis=1)
    assert 0.2 < exact.mean() < 0.8
    np.testing.assert_array_equal(test.contains(points), exact)
    tree = build_tree([box], [np.ones(6)], np.array([0]), 1)
    evaluate = python_evaluator(python_source(tree, np.ones((1, 1, 3)), np.zeros((1, 1)), A, bound))
    np.testing.assert_array_equal(np.array([evaluate(p) is not None for p in points.tolist()]), exact)


def test_a_law_written_without_its_neutral_operations_gives_the_same_bits() -> None:
    """A leaf leaves out a bias of -0.0 and writes a gain of 1.0 as the bare t_j: on every pair of
    special and ordinary values (signed zeros, infinities, NaN) the sum has the bits of the one
    written out in full."""
    values = [0.0, -0.0, 1.5, -2.25e-300, 3.0e300, math.inf, -math.inf, math.nan]
    for bias, gains in itertools.product([-0.0, 0.0, 0.25], [[1.0, -0.5], [0.0, 1.0], [1.0, 1.0]]):
        lean = compile(codegen_module._output(gains, bias), "<lean>", "eval")
        full = compile(_affine(gains, bias), "<full>", "eval")
        for t0, t1 in itertools.product(values, repeat=2):
            point = {"t0": t0, "t1": t1}
            assert struct.pack("d", eval(lean, point)) == struct.pack("d", eval(full, point)), \
                (bias, gains, t0, t1)
    assert "-0.0" not in codegen_module._output([1.0, 2.0], -0.0)
    assert codegen_module._output([0.0, 0.0], -0.0) == "-0.0"
