"""The point-location tree against brute-force region membership on hand-built partitions.

The partition builders here are shared with the C-export and plot tests and with the tree benchmark.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.explicit._settings import MEMBERSHIP_TOL
from services.explicit.codegen import python_evaluator, python_source
from services.explicit.tree import SearchTree, build_tree


def point_evaluator(tree: SearchTree, laws_K: np.ndarray, laws_k: np.ndarray, A_F: np.ndarray,
                    bound_F: np.ndarray):
    """The single-point evaluator that ``law.point`` runs (the generated one), over a bare tree."""
    return python_evaluator(python_source(tree, laws_K, laws_k, A_F, bound_F))

N_POINTS = 10_000
#: Sample points closer than this to a region boundary (unit rows, θ units) are not used: there the
#: brute-force answer and the tree may legitimately differ by rounding.
BOUNDARY_MARGIN = 1e-9


@dataclass
class Partition:
    """A partition of the box [lo, hi] with one affine law per region: u = K_j θ + k_j."""

    region_A: list[np.ndarray]
    region_b: list[np.ndarray]
    law_of_region: np.ndarray
    laws_K: np.ndarray
    laws_k: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @property
    def n_laws(self) -> int:
        return int(self.laws_K.shape[0])

    @property
    def A_F(self) -> np.ndarray:
        """The box as rows of unit norm in the scaled parameter, the solver's convention for F."""
        eye = np.eye(self.lo.size) / (0.5 * (self.hi - self.lo))
        return np.vstack([eye, -eye])

    @property
    def b_F(self) -> np.ndarray:
        half = 0.5 * (self.hi - self.lo)
        return np.concatenate([self.hi / half, -self.lo / half])

    def tree(self) -> SearchTree:
        return build_tree(self.region_A, self.region_b, self.law_of_region, self.n_laws)

    def evaluator(self, tree: SearchTree):
        return point_evaluator(tree, self.laws_K, self.laws_k, self.A_F, self.b_F + MEMBERSHIP_TOL)

    def reference(self, points: np.ndarray, laws: np.ndarray) -> np.ndarray:
        """u at each point given the law of its region."""
        return np.einsum("kij,kj->ki", self.laws_K[laws], points) + self.laws_k[laws]


def box_rows(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    eye = np.eye(lo.size)
    return np.vstack([eye, -eye]), np.concatenate([hi, -lo])


def random_laws(
    rng: np.random.Generator, n_regions: int, n_laws: int | None, n_out: int, ntheta: int
) -> tuple[np.ndarray, ...]:
    """A law index per region (each region its own when n_laws is None, else every one of n_laws used
    at least once, in random order) and random affine laws K (n_laws, n_out, nθ), k (n_laws, n_out)."""
    if n_laws is None:
        laws = np.arange(n_regions)
    else:
        laws = np.concatenate([np.arange(n_laws), rng.integers(0, n_laws, n_regions - n_laws)])
        rng.shuffle(laws)
    n = int(laws.max()) + 1
    return laws, rng.normal(size=(n, n_out, ntheta)), rng.normal(size=(n, n_out))


def saturated_1d() -> Partition:
    """u = sat(1.5 θ) on θ ∈ [-2, 2]: three regions split at θ = ±2/3."""
    K = np.array([[[0.0]], [[1.5]], [[0.0]]])
    k = np.array([[-1.0], [0.0], [1.0]])
    A = [np.array([[1.0], [-1.0]])] * 3
    b = [np.array([-2 / 3, 2.0]), np.array([2 / 3, 2 / 3]), np.array([2.0, -2 / 3])]
    return Partition(A, b, np.arange(3), K, k, np.array([-2.0]), np.array([2.0]))


def saturated_2d() -> Partition:
    """u = sat(K θ) with K = [1, -0.5] on the box [-2, 2] × [-3, 3], rows deliberately not unit-norm."""
    lo, hi = np.array([-2.0, -3.0]), np.array([2.0, 3.0])
    gain = np.array([1.0, -0.5])
    Ab, bb = box_rows(lo, hi)
    A = [np.vstack([Ab, 4 * gain]), np.vstack([Ab, gain, -gain]), np.vstack([Ab, -3 * gain])]
    b = [np.append(bb, -4.0), np.concatenate([bb, [1.0, 1.0]]), np.append(bb, -3.0)]
    K = np.array([[[0.0, 0.0]], [gain], [[0.0, 0.0]]])
    k = np.array([[-1.0], [0.0], [1.0]])
    return Partition(A, b, np.arange(3), K, k, lo, hi)


def box_grid(cells: tuple[int, ...], n_laws: int | None, seed: int, n_out: int = 1) -> Partition:
    """The box [-1, 1]^nθ cut into a grid; each cell gets a random law (every cell its own when
    ``n_laws`` is None)."""
    rng = np.random.default_rng(seed)
    ntheta = len(cells)
    edges = [np.linspace(-1.0, 1.0, c + 1) for c in cells]
    A, b = [], []
    for index in itertools.product(*(range(c) for c in cells)):
        lo = np.array([edges[d][i] for d, i in enumerate(index)])
        hi = np.array([edges[d][i + 1] for d, i in enumerate(index)])
        rows, rhs = box_rows(lo, hi)
        A.append(rows)
        b.append(rhs)
    laws, K, k = random_laws(rng, len(A), n_laws, n_out, ntheta)
    return Partition(A, b, laws, K, k, -np.ones(ntheta), np.ones(ntheta))



def voronoi(n_sites: int, ntheta: int, seed: int, *, n_laws: int | None = None, n_out: int = 2) -> Partition:
    """Nearest-site cells of random sites in a box with very different units per coordinate.

    Cell i = {θ : |s − s_i| ≤ |s − s_j| ∀ j} ∩ box, written in θ units through s = (θ − c) / d, and
    kept with all its redundant rows, as a stress of the candidate filtering.
    """
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-5.0, 5.0, ntheta)
    half = 10.0 ** rng.uniform(-2.0, 3.0, ntheta)
    sites = rng.uniform(-1.0, 1.0, (n_sites, ntheta))
    A, b = [], []
    box_s, rhs_s = box_rows(-np.ones(ntheta), np.ones(ntheta))
    for i in range(n_sites):
        others = np.delete(sites, i, axis=0)
        rows_s = np.vstack([2.0 * (others - sites[i]), box_s])
        rhs = np.concatenate([(others**2).sum(1) - (sites[i] ** 2).sum(), rhs_s])
        # rows_s · (θ − c)/d ≤ rhs   ⇔   (rows_s / d) θ ≤ rhs + (rows_s / d) c
        rows = rows_s / half
        A.append(rows)
        b.append(rhs + rows @ centre)
    laws, K, k = random_laws(rng, n_sites, n_laws, n_out, ntheta)
    return Partition(A, b, laws, K, k, centre - half, centre + half)


def interior_points(partition: Partition, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Uniform points of the box that lie inside exactly one region by BOUNDARY_MARGIN, and the law of
    that region found by checking every region's inequalities."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(partition.lo, partition.hi, (2 * n, partition.lo.size))
    region = np.full(points.shape[0], -1)
    inside_count = np.zeros(points.shape[0], dtype=int)
    near_boundary = np.zeros(points.shape[0], dtype=bool)
    for r, (A, b) in enumerate(zip(partition.region_A, partition.region_b, strict=True)):
        norms = np.linalg.norm(A, axis=1)
        slack = ((points @ A.T - b) / norms).max(axis=1)
        inside = slack < -BOUNDARY_MARGIN
        near_boundary |= np.abs(slack) <= BOUNDARY_MARGIN
        inside_count += inside
        region[inside] = r
    keep = (inside_count == 1) & ~near_boundary
    assert keep.sum() >= n, "too few sample points away from the region boundaries"
    points, region = points[keep][:n], region[keep][:n]
    return points, partition.law_of_region[region]


def tree_paths(tree: SearchTree) -> list[int]:
    """Depth of every leaf, found by walking the arrays."""
    if tree.root < 0:
        return [0]
    depths, stack = [], [(tree.root, 0)]
    while stack:
        node, level = stack.pop()
        for child in (tree.left[node], tree.right[node]):
            if child < 0:
                depths.append(level + 1)
            else:
                stack.append((int(child), level + 1))
    return depths


def wedge(delta: float, seed: int = 0) -> Partition:
    """The box [-1, 1]^3 with a thin wedge W = {0 ≤ z ≤ δ y} (law 4) between a bottom z ≤ 0 and a top
    {z ≥ 0, z ≥ δ y}, both cut by x = -0.5 and x = 0 and, between those, by y = 0.9 (laws 0 … 3).

    The top's facets z = 0 and z = δ y meet along the x-axis at an angle δ, and so do W's: the edge
    of W on the x-axis lies on two rows whose Gram matrix has an eigenvalue ~δ²/2. Splitting at x = 0
    crosses that edge; a rank test that takes the edge for none loses the vertex (0, 0, 0) and with it
    most of W's left part, which then lies entirely on one side of y = 0.9 by its remaining points.
    """
    rng = np.random.default_rng(seed)
    lo, hi = -np.ones(3), np.ones(3)
    box_A, box_b = box_rows(lo, hi)
    below, above = (np.array([0.0, 0.0, 1.0]), 0.0), (np.array([0.0, 0.0, -1.0]), 0.0)
    over_wedge, under_wedge = (np.array([0.0, delta, -1.0]), 0.0), (np.array([0.0, -delta, 1.0]), 0.0)

    def x_at_most(v: float) -> tuple[np.ndarray, float]:
        return np.array([1.0, 0.0, 0.0]), v

    def x_at_least(v: float) -> tuple[np.ndarray, float]:
        return np.array([-1.0, 0.0, 0.0]), -v

    def y_at_most(v: float) -> tuple[np.ndarray, float]:
        return np.array([0.0, 1.0, 0.0]), v

    def y_at_least(v: float) -> tuple[np.ndarray, float]:
        return np.array([0.0, -1.0, 0.0]), -v

    strips = [[x_at_most(-0.5)], [x_at_least(-0.5), x_at_most(0.0), y_at_most(0.9)],
              [x_at_least(-0.5), x_at_most(0.0), y_at_least(0.9)], [x_at_least(0.0)]]
    rows = [[below, *strip] for strip in strips] + [[above, over_wedge, *strip] for strip in strips]
    rows.append([above, under_wedge])
    A = [np.vstack([box_A, *(a for a, _ in r)]) for r in rows]
    b = [np.concatenate([box_b, [c for _, c in r]]) for r in rows]
    laws = np.array([0, 1, 2, 3, 0, 1, 2, 3, 4])
    return Partition(A, b, laws, rng.normal(size=(5, 1, 3)), rng.normal(size=(5, 1)), lo, hi)


def wedge_points(delta: float, n: int, seed: int) -> np.ndarray:
    """Points on W's middle surface z = δ y / 2, at least δ/40 inside W."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-1.0, 1.0, n), rng.uniform(0.05, 1.0, n)
    return np.column_stack([x, y, 0.5 * delta * y])


PARTITIONS = {
    "saturated-1d": saturated_1d,
    "saturated-2d": saturated_2d,
    "grid-2d-distinct": lambda: box_grid((8, 8), None, seed=1),
    "grid-3d-shared": lambda: box_grid((4, 3, 5), 7, seed=2),
    "voronoi-2d": lambda: voronoi(40, 2, seed=3),
    "voronoi-3d-shared": lambda: voronoi(40, 3, seed=4, n_laws=10),
    "voronoi-4d": lambda: voronoi(16, 4, seed=5),
}


@pytest.fixture(scope="module", params=sorted(PARTITIONS))
def case(request) -> tuple[Partition, SearchTree]:
    partition = PARTITIONS[request.param]()
    return partition, partition.tree()


def test_locate_agrees_with_brute_force(case) -> None:
    partition, tree = case
    points, expected = interior_points(partition, N_POINTS, seed=11)
    batch = tree.locate_batch(points)
    single = np.array([tree.locate(p) for p in points])
    np.testing.assert_array_equal(batch, expected)
    np.testing.assert_array_equal(single, expected)
    # A plain list takes the same path as an array.
    assert tree.locate(points[0].tolist()) == expected[0]


def test_reported_shape_matches_the_arrays(case) -> None:
    partition, tree = case
    depths = tree_paths(tree)
    assert tree.depth == max(depths)
    assert tree.n_leaves == len(depths) == tree.n_nodes + 1
    used = set(tree.locate_batch(interior_points(partition, 2000, seed=12)[0]).tolist())
    assert used == set(range(partition.n_laws))
    # No binary tree with fewer levels can hold n_laws distinct leaves, and balanced splits keep the
    # depth within a small factor of the least depth that its number of leaves allows.
    floor = math.ceil(math.log2(partition.n_laws)) if partition.n_laws > 1 else 0
    assert floor <= tree.depth <= 2 * math.ceil(math.log2(tree.n_leaves)) + 4
    assert tree.nbytes == tree.n_nodes * (8 * tree.ntheta + 8 + 16)


def test_balanced_splits_are_optimal_on_a_grid() -> None:
    """An 8 × 8 grid of distinct laws is located in exactly 6 tests by halving along the grid lines."""
    tree = box_grid((8, 8), None, seed=1).tree()
    assert tree.depth == 6
    assert tree.n_leaves == 64


def test_merged_laws_shrink_the_tree() -> None:
    """With 7 laws over 60 boxes the tree has fewer leaves than regions, and one leaf per law at least."""
    partition = box_grid((4, 3, 5), 7, seed=2)
    tree = partition.tree()
    assert partition.n_laws <= tree.n_leaves < len(partition.region_A)


def test_single_law_is_a_leaf() -> None:
    partition = box_grid((3, 3), 1, seed=0)
    tree = partition.tree()
    assert (tree.root, tree.depth, tree.n_nodes, tree.n_leaves) == (-1, 0, 0, 1)
    assert tree.locate([0.3, -0.2]) == 0
    np.testing.assert_array_equal(tree.locate_batch(np.zeros((5, 2))), np.zeros(5))


def test_dict_round_trip_through_json(case) -> None:
    partition, tree = case
    copy = SearchTree.from_dict(json.loads(json.dumps(tree.to_dict())))
    for name in ("normal", "offset", "left", "right"):
        np.testing.assert_array_equal(getattr(copy, name), getattr(tree, name))
    assert (copy.root, copy.depth) == (tree.root, tree.depth)
    points, expected = interior_points(partition, 500, seed=13)
    np.testing.assert_array_equal(copy.locate_batch(points), expected)


def test_overlapping_regions_are_refused() -> None:
    A, b = box_rows(np.zeros(2), np.ones(2))
    A2, b2 = box_rows(np.array([0.5, 0.0]), np.array([1.5, 1.0]))
    with pytest.raises(ValueError, match="regions 0 and 1 .* overlap"):
        build_tree([A, A2], [b, b2], np.array([0, 1]), 2)


def test_overlap_inside_a_partition_is_refused() -> None:
    """A region laid over two cells of a grid, with a law of its own: an overlap of radius 0.25."""
    partition = box_grid((4, 4), None, seed=7)
    A, b = box_rows(np.array([-0.5, -0.5]), np.array([0.5, 0.5]))
    with pytest.raises(ValueError, match="overlap in a set of Chebyshev radius 0.25"):
        build_tree([*partition.region_A, A], [*partition.region_b, b],
                   np.append(partition.law_of_region, partition.n_laws), partition.n_laws + 1)


@pytest.mark.parametrize("delta", [1e-6, 1e-5])
def test_an_edge_between_nearly_parallel_facets_is_crossed(delta: float) -> None:
    """The wedge's left part keeps its vertex on the x-axis, so every point of W is located to W.

    With an edge test by the Gram eigenvalue against 1e-12 (before), 904 of 4000 points on W's middle
    surface went to the top's or the bottom's laws at δ = 1e-6.
    """
    partition = wedge(delta)
    tree = partition.tree()
    points = wedge_points(delta, 4000, seed=21)
    np.testing.assert_array_equal(tree.locate_batch(points), np.full(len(points), 4))
    np.testing.assert_array_equal([tree.locate(p) for p in points.tolist()], np.full(len(points), 4))
    others, expected = interior_points(partition, 2000, seed=22)
    np.testing.assert_array_equal(tree.locate_batch(others), expected)


def test_thin_overlap_of_a_shared_facet_is_tolerated() -> None:
    """Two regions whose copies of the shared facet x = 1 differ by ~1e-6 (a tilted lens of overlap)."""
    A_left, b_left = box_rows(np.zeros(2), np.array([1.0, 1.0]))
    A_right, b_right = box_rows(np.array([0.0, 0.0]), np.array([2.0, 1.0]))
    A_right[2], b_right[2] = [-1.0, 1e-6], -(1.0 - 1e-6)
    tree = build_tree([A_left, A_right], [b_left, b_right], np.array([0, 1]), 2)
    rng = np.random.default_rng(19)
    points = rng.uniform([0.0, 0.0], [2.0, 1.0], (5000, 2))
    points = points[np.abs(points[:, 0] - 1.0) > 1e-5]
    np.testing.assert_array_equal(tree.locate_batch(points), (points[:, 0] > 1.0).astype(int))


def test_empty_region_is_refused() -> None:
    A, b = box_rows(np.zeros(2), np.ones(2))
    with pytest.raises(ValueError, match="empty interior"):
        build_tree([A, A], [b, -b], np.array([0, 1]), 2)


def test_progress_reports_every_node() -> None:
    calls: list[tuple[int, int]] = []
    partition = voronoi(20, 2, seed=6)
    tree = build_tree(partition.region_A, partition.region_b, partition.law_of_region, partition.n_laws,
                      progress=lambda done, open_: calls.append((done, open_)))
    assert [done for done, _ in calls] == list(range(1, len(calls) + 1))
    assert len(calls) >= tree.n_nodes + tree.n_leaves
    assert calls[-1][1] == 0


def test_point_evaluator_agrees_and_refuses_points_outside(case) -> None:
    partition, tree = case
    evaluate = partition.evaluator(tree)
    points, expected = interior_points(partition, 2000, seed=14)
    reference = partition.reference(points, expected)
    values = np.array([evaluate(p) for p in points.tolist()])
    np.testing.assert_allclose(values, reference, rtol=1e-12, atol=1e-12)
    width = partition.hi - partition.lo
    outside = partition.lo + width * np.array([[1.01] + [0.5] * (width.size - 1), [-0.01] * width.size])
    assert all(evaluate(p) is None for p in outside.tolist())
    assert evaluate([math.nan] * width.size) is None
    # On the boundary of F, within the tolerance, θ is still inside.
    assert evaluate(partition.hi.tolist()) is not None


def random_mpqp(seed: int, nz: int = 4, m: int = 10, ntheta: int = 3):
    """A strictly convex mp-QP with z = 0 feasible at θ = 0 (b > 0) over the box [-2, 2]^nθ."""
    from services.explicit import MPQP

    rng = np.random.default_rng(seed)
    M = rng.normal(size=(nz, nz))
    return MPQP(M @ M.T + np.eye(nz), rng.normal(size=nz), rng.normal(size=(nz, ntheta)),
                rng.normal(size=(m, nz)), rng.uniform(0.5, 2.0, m), rng.normal(size=(m, ntheta)),
                -2.0 * np.ones(ntheta), 2.0 * np.ones(ntheta))


def solved_partition(seed: int) -> tuple[Partition, object]:
    """The solver's partition of a random mp-QP (applied output z_0) as a Partition, and the law."""
    from services.explicit import solve

    problem = random_mpqp(seed)
    law = solve(problem, outputs=[0])
    partition = Partition([r.A_r for r in law.regions], [r.b_r for r in law.regions], law.law_of_region,
                          law.laws_K, law.laws_k, problem.theta_min, problem.theta_max)
    return partition, law


@pytest.mark.parametrize("seed", [0, 3])
def test_tree_over_a_solved_mpqp(seed: int) -> None:
    partition, law = solved_partition(seed)
    tree = law.tree
    points, expected = interior_points(partition, N_POINTS, seed=15)
    np.testing.assert_array_equal(tree.locate_batch(points), expected)
    np.testing.assert_array_equal([tree.locate(p) for p in points.tolist()], expected)
    depths = tree_paths(tree)
    assert tree.depth == max(depths) <= 2 * math.ceil(math.log2(tree.n_leaves)) + 4
    # The region interiors sampled here lie in F, so the single-point evaluator must accept them.
    evaluate = point_evaluator(tree, law.laws_K, law.laws_k, law.A_F, law.b_F + MEMBERSHIP_TOL)
    values = np.array([evaluate(p) for p in points[:2000].tolist()])
    np.testing.assert_allclose(values, partition.reference(points[:2000], expected[:2000]),
                               rtol=1e-9, atol=1e-9)


def feasible_tree(partition: Partition, law) -> SearchTree:
    """The tree over a solved partition that also tests F's general rows below its leaves."""
    return build_tree(partition.region_A, partition.region_b, partition.law_of_region, partition.n_laws,
                      centres=[r.center for r in law.regions],
                      feasible_set=(law.A_F, law.b_F + MEMBERSHIP_TOL))


def box_points_clear_of_F(partition: Partition, law, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of the parameter box at least 1e-7 (scaled) from F's boundary, and which lie outside F."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(partition.lo, partition.hi, (n, partition.lo.size))
    slack = (points @ law.A_F.T - law.b_F).max(axis=1)
    clear = np.abs(slack) > 1e-7
    return points[clear], slack[clear] > 0


@pytest.mark.parametrize("seed", [0, 3])
def test_tree_that_tests_the_feasible_set(seed: int) -> None:
    partition, law = solved_partition(seed)
    tree = feasible_tree(partition, law)
    assert tree.outside == partition.n_laws
    points, expected = interior_points(partition, N_POINTS, seed=16)
    np.testing.assert_array_equal(tree.locate_batch(points), expected)
    box, outside = box_points_clear_of_F(partition, law, N_POINTS, seed=17)
    assert 0 < outside.sum() < outside.size
    found = tree.locate_batch(box)
    np.testing.assert_array_equal(found == tree.outside, outside)
    np.testing.assert_array_equal([tree.locate(p) for p in box.tolist()], found)
    evaluate = point_evaluator(tree, law.laws_K, law.laws_k, law.A_F, law.b_F + MEMBERSHIP_TOL)
    reference = law.evaluate(box)
    for p, row, out in zip(box[:2000].tolist(), reference[:2000], outside[:2000], strict=True):
        value = evaluate(p)
        assert (value is None) == out
        if value is not None:
            np.testing.assert_allclose(value, row, rtol=1e-9, atol=1e-9)
    copy = SearchTree.from_dict(json.loads(json.dumps(tree.to_dict())))
    assert copy.outside == tree.outside
    np.testing.assert_array_equal(copy.locate_batch(box), found)


def test_deep_trees_fall_back_to_the_node_loop(monkeypatch) -> None:
    """Trees deeper than the nesting limit of generated source are descended by a loop; same answers."""
    import services.explicit.tree as tree_module

    partition = voronoi(40, 3, seed=4, n_laws=10)
    nested = partition.tree()
    monkeypatch.setattr(tree_module, "_MAX_NESTED_DEPTH", 2)
    looped = SearchTree.from_dict(nested.to_dict())
    points, expected = interior_points(partition, 3000, seed=18)
    np.testing.assert_array_equal([looped.locate(p) for p in points.tolist()], expected)
    evaluate = partition.evaluator(looped)
    values = np.array([evaluate(p) for p in points.tolist()])
    np.testing.assert_allclose(values, partition.reference(points, expected), rtol=1e-12, atol=1e-12)
    assert evaluate((partition.hi + 1.0).tolist()) is None


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    ntheta=st.integers(2, 4),
    n_sites=st.integers(2, 24),
    shared_laws=st.booleans(),
)
def test_locate_agrees_with_brute_force_on_random_partitions(seed: int, ntheta: int, n_sites: int,
                                                             shared_laws: bool) -> None:
    """Random Voronoi partitions, badly scaled, laws distinct or shared: the tree (batch and single
    point) names the law of the one region that contains each sample point (brute-force search)."""
    n_laws = max(1, n_sites // 3) if shared_laws else None
    partition = voronoi(n_sites, ntheta, seed=seed, n_laws=n_laws)
    tree = partition.tree()
    points, expected = interior_points(partition, 400, seed=seed + 1)
    np.testing.assert_array_equal(tree.locate_batch(points), expected)
    np.testing.assert_array_equal([tree.locate(p) for p in points.tolist()], expected)


@settings(max_examples=15, deadline=None)
@given(log_delta=st.floats(-6.0, -2.0), seed=st.integers(0, 2**31 - 1))
def test_wedges_of_any_angle_are_located(log_delta: float, seed: int) -> None:
    delta = 10.0**log_delta
    partition = wedge(delta, seed)
    tree = partition.tree()
    points = wedge_points(delta, 500, seed=seed)
    np.testing.assert_array_equal(tree.locate_batch(points), np.full(len(points), 4))
    others, expected = interior_points(partition, 500, seed=seed + 1)
    np.testing.assert_array_equal(tree.locate_batch(others), expected)
