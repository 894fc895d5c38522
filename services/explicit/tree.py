"""Binary search tree for point location in a polyhedral partition (Tøndel, Johansen & Bemporad 2003).

Every internal node holds a hyperplane; a point goes left when  normalᵀθ ≤ offset  and right otherwise.
Every leaf holds one applied law  u = K_j θ + k_j.  The hyperplanes are facet hyperplanes of the
regions, chosen at each node so that the distinct laws split as evenly as possible, which keeps the
depth near log2(number of laws) rather than log2(number of regions).

The tree locates; unless built with ``feasible_set`` (then θ outside F reaches a leaf "outside"), a θ
outside the feasible set still reaches some law's leaf. :func:`point_evaluator` adds the feasible-set
test and the affine laws in a plain single-point evaluator; ``law(theta)`` uses the faster one that
services.explicit.codegen generates, and the tests check the two against each other.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.spatial import HalfspaceIntersection, QhullError

from ._settings import (
    RADIUS_TOL,
    TREE_CLIP_LP_DEPTH,
    TREE_EDGE_RANK_TOL,
    TREE_FEASIBLE_ROW_TOL,
    TREE_OVERLAP_RADIUS,
    TREE_PLANE_TOL,
    TREE_REENUMERATE_GROWTH,
    TREE_VERTEX_TOL,
)
from .polytope import chebyshev, normalise

#: Points descended together by locate_batch: blocks of this size stay in cache; on EMPSC N_p = 8
#: 32768 gave 3.1 Mpoints/s against 2.9 for 8192 and 3.0 for 131072 (one core).
_BATCH_CHUNK = 32_768
#: Deepest tree compiled into nested if/else source (Python's parser allows 100 indentation levels);
#: deeper trees are descended by a loop over the node tuples.
_MAX_NESTED_DEPTH = 90
#: Candidate planes scored exactly at a node; more are first ranked by a cheap proxy (see _score).
#: On EMPSC N_p = 8 (247 laws) 200 found the same tree as scoring all (depth 18, 5588 nodes), 48 a
#: deeper one (19, 5846) in 25 % less build time.
_SCORED_CANDIDATES = 200
#: Bits of _Piece.sides: the piece reaches the left side of a plane (slack ≤ 0), the right (slack > 0).
_LEFT = 1
_RIGHT = 2
#: Fixed irrational weights that project a rounded point to one number (see _unique_points).
_HASH = np.sqrt(np.array([2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71], float))


def _leaf(law: int) -> int:
    return -(law + 1)


@dataclass(eq=False)
class SearchTree:
    """A binary search tree over θ stored as flat arrays (see the module docstring).

    Attributes
    ----------
    normal, offset:
        Node i sends θ left when ``normal[i] @ θ <= offset[i]``; shape (n_nodes, nθ) and (n_nodes,).
    left, right:
        Children of node i: an index ≥ 0 is a node, a negative value −(j+1) is a leaf holding law j.
    root:
        The first node to visit, 0, or a leaf code when the whole partition has one law.
    depth:
        Hyperplanes tested on the longest path from the root to a leaf.
    outside:
        None, or the law index (n_laws) of the leaves that mean "θ outside F" when the tree was built
        with ``feasible_set`` and tests the rows of F on more than one coordinate itself.
    """

    normal: np.ndarray
    offset: np.ndarray
    left: np.ndarray
    right: np.ndarray
    root: int
    depth: int
    outside: int | None = None
    _nodes: tuple = field(init=False, repr=False)
    _children: np.ndarray = field(init=False, repr=False)
    _locate: Callable[[Sequence[float]], int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.normal = np.ascontiguousarray(self.normal, dtype=float).reshape(-1, self.normal.shape[-1])
        self.offset = np.ascontiguousarray(self.offset, dtype=float).reshape(-1)
        self.left = np.ascontiguousarray(self.left, dtype=np.int64).reshape(-1)
        self.right = np.ascontiguousarray(self.right, dtype=np.int64).reshape(-1)
        self.root = int(self.root)
        self.depth = int(self.depth)
        self.outside = None if self.outside is None else int(self.outside)
        n = self.normal.shape[0]
        if not (self.offset.shape == self.left.shape == self.right.shape == (n,)):
            raise ValueError("normal, offset, left and right must describe the same number of nodes")
        children = np.concatenate([self.left, self.right, [self.root]])
        if np.any(children >= n):
            raise ValueError("a child index points past the last node")
        # One tuple per node, (a_1, …, a_nθ, offset, left, right), so that the single-point descent
        # touches only Python floats and ints: indexing numpy arrays element-wise costs ~100 ns each.
        self._nodes = tuple(
            (*row, c, lo, hi)
            for row, c, lo, hi in zip(
                self.normal.tolist(), self.offset.tolist(), self.left.tolist(), self.right.tolist(),
                strict=True,
            )
        )
        self._locate = _compile_locate(self)
        self._children = np.stack([self.left, self.right], axis=1)

    @property
    def ntheta(self) -> int:
        return int(self.normal.shape[1])

    @property
    def n_nodes(self) -> int:
        """Internal nodes (hyperplane tests)."""
        return int(self.normal.shape[0])

    @property
    def n_leaves(self) -> int:
        return int(np.count_nonzero(self.left < 0) + np.count_nonzero(self.right < 0) + (self.root < 0))

    @property
    def nbytes(self) -> int:
        """Bytes of the node arrays as stored here (float64 hyperplanes, int64 children)."""
        return int(self.normal.nbytes + self.offset.nbytes + self.left.nbytes + self.right.nbytes)

    def locate(self, theta: Sequence[float] | np.ndarray) -> int:
        """Index of the law whose leaf contains θ; ``outside`` for θ outside F when the tree tests F,
        and otherwise the law of whichever cell θ falls in (θ is assumed to lie in the partition)."""
        if isinstance(theta, np.ndarray):
            theta = theta.tolist()
        return self._locate(theta)

    def locate_batch(self, thetas: np.ndarray) -> np.ndarray:
        """Law index of every row of ``thetas`` (k, nθ), descending all points one level at a time."""
        thetas = np.asarray(thetas, dtype=float)
        if thetas.ndim != 2 or thetas.shape[1] != self.ntheta:
            raise ValueError(f"thetas must have shape (k, {self.ntheta}), got {thetas.shape}")
        leaf = np.empty(thetas.shape[0], dtype=np.int64)
        for lo in range(0, thetas.shape[0], _BATCH_CHUNK):
            leaf[lo:lo + _BATCH_CHUNK] = self._descend(thetas[lo:lo + _BATCH_CHUNK])
        return -leaf - 1

    def _descend(self, thetas: np.ndarray) -> np.ndarray:
        """Leaf codes of a block of points. The points still descending are kept packed (their
        coordinates, node and position), so that each level touches only those."""
        leaf = np.full(thetas.shape[0], self.root, dtype=np.int64)
        if self.root < 0:
            return leaf
        position = np.arange(thetas.shape[0])
        node = leaf.copy()
        for _ in range(self.depth):
            # ~(a ≤ c) rather than a > c sends NaN right, as the single-point descent does.
            right = ~(np.einsum("ij,ij->i", self.normal[node], thetas) <= self.offset[node])
            node = self._children[node, right.astype(np.intp)]
            done = node < 0
            if done.any():
                leaf[position[done]] = node[done]
                going = ~done
                if not going.any():
                    break
                position, node, thetas = position[going], node[going], thetas[going]
        return leaf

    def to_dict(self) -> dict:
        """Plain lists and ints, for a JSON law file; :meth:`from_dict` inverts it exactly."""
        return {
            "ntheta": self.ntheta,
            "root": self.root,
            "depth": self.depth,
            "normal": self.normal.tolist(),
            "offset": self.offset.tolist(),
            "left": self.left.tolist(),
            "right": self.right.tolist(),
            "outside": self.outside,
        }

    @classmethod
    def from_dict(cls, data: dict) -> SearchTree:
        ntheta = int(data["ntheta"])
        return cls(
            normal=np.array(data["normal"], dtype=float).reshape(-1, ntheta),
            offset=np.array(data["offset"], dtype=float),
            left=np.array(data["left"], dtype=np.int64),
            right=np.array(data["right"], dtype=np.int64),
            root=int(data["root"]),
            depth=int(data["depth"]),
            outside=data.get("outside"),
        )


def _unrolled(ntheta: int) -> tuple[str, str, str]:
    """Source fragments for the generated single-point functions: the unpacked θ (``t0, t1, …``), the
    unpacked coefficients (``a0, a1, …``) and their dot product written out."""
    coords = [f"t{i}" for i in range(ntheta)]
    names = [f"a{i}" for i in range(ntheta)]
    dot = " + ".join(f"{a} * {t}" for a, t in zip(names, coords, strict=True))
    return ", ".join(coords), ", ".join(names), dot


def _descent(ntheta: int, root: int) -> str:
    """Source of the descent from ``root`` to a leaf over the tuple ``nodes``; ends with ``node`` < 0."""
    _, names, dot = _unrolled(ntheta)
    return (
        f"    node = {root}\n"
        "    while node >= 0:\n"
        f"        {names}, c, lo, hi = nodes[node]\n"
        f"        node = lo if {dot} <= c else hi\n"
    )


def _generated(source: str, namespace: dict) -> Callable:
    """Compile the source of one function ``f`` over the given globals and return it.

    The single-point path is what a controller runs once per sampling period; a generic loop
    (``sum(map(mul, a, θ))`` per node) cost about twice as much at nθ = 6 (9.1 against 4.7 µs on a
    depth-9 grid tree) as the dot product written out over local variables.
    """
    exec(compile(source, "<explicit law>", "exec"), namespace)
    return namespace["f"]


def _affine(coefficients: Sequence[float], constant: float | None = None) -> str:
    """``c + a_0 * t0 + …`` with the numbers as exact literals and the zero terms left out."""
    terms = [] if constant is None else [repr(float(constant))]
    terms += [f"{float(a)!r} * t{j}" for j, a in enumerate(coefficients) if a != 0.0]
    return " + ".join(terms) or "0.0"


def _branches(tree: SearchTree, leaf_source: Callable[[int], str]) -> str | None:
    """The tree as nested ``if aᵀθ <= c: … else: …`` source over t0 … t(nθ−1), the numbers as literals
    and the zero coefficients left out (most EMPSC planes have 4 or 5 of 6); ``leaf_source(j)`` is
    the statement at the leaf of law j. None when the tree is too deep to nest.

    Against the table-driven loop this removes the per-node tuple indexing and unpacking: on EMPSC
    N_p = 8 (depth 18) it took a look-up from 1.9 to 1.3 µs, and a look-up with the F test and the
    law from 4.1 to 2.8 µs (one core of a loaded machine).
    """
    if tree.depth > _MAX_NESTED_DEPTH:
        return None
    lines: list[str] = []
    stack: list[tuple[int | None, int]] = [(tree.root, 1)]
    while stack:
        node, indent = stack.pop()
        pad = "    " * indent
        if node is None:
            lines.append(pad + "else:")
        elif node < 0:
            lines.append(pad + leaf_source(-node - 1))
        else:
            lines.append(f"{pad}if {_affine(tree.normal[node].tolist())} <= {float(tree.offset[node])!r}:")
            stack += [(int(tree.right[node]), indent + 1), (None, indent), (int(tree.left[node]), indent + 1)]
    return "\n".join(lines) + "\n"


def _compile_locate(tree: SearchTree) -> Callable[[Sequence[float]], int]:
    coords, _, _ = _unrolled(tree.ntheta)
    head = f"def f(theta):\n    {coords}, = theta\n"
    nested = _branches(tree, lambda law: f"return {law}")
    if nested is not None:
        return _generated(head + nested, {})
    return _generated(head + _descent(tree.ntheta, tree.root) + "    return -node - 1\n",
                      {"nodes": tree._nodes})


# ----------------------------------------------------------------------------------------------------
# Construction
# ----------------------------------------------------------------------------------------------------


@dataclass
class _Piece:
    """The part of one region inside the current node's cell, in scaled coordinates.

    ``vertices`` holds every vertex of the piece, and possibly more of its boundary points (see
    :func:`_edges`); ``tight[i, j]`` says that row j of (A, b) holds with equality at vertices[i].
    ``enumerated`` is the number of vertices when they were last enumerated by Qhull. ``sides[h]``
    caches which sides of split candidate h the piece reaches (``_LEFT | _RIGHT`` bits, 0 not yet
    known): a piece that passes a node uncut meets the same candidates again in the child.
    """

    region: int
    law: int
    A: np.ndarray
    b: np.ndarray
    vertices: np.ndarray
    tight: np.ndarray
    planes: np.ndarray
    enumerated: int
    sides: np.ndarray

    @functools.cached_property
    def mean(self) -> np.ndarray:
        """The mean of the points (the scoring proxy's stand-in for the piece), computed once if asked."""
        return self.vertices.mean(axis=0)

    @functools.cached_property
    def radius(self) -> float:
        """The largest distance of a point from :attr:`mean`."""
        return float(np.sqrt(np.max(np.sum((self.vertices - self.mean) ** 2, axis=1))))


def _enumerated(A: np.ndarray, b: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of {A s ≤ b} (unit rows) around the interior point ``centre``, and their tight rows."""
    vertices = _polytope_vertices(A, b, centre)
    return _unique_points(vertices, np.abs(vertices @ A.T - b) <= TREE_VERTEX_TOL)


def _polytope_vertices(A: np.ndarray, b: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Vertices of the bounded polytope {A s ≤ b} around the interior point ``centre``."""
    if A.shape[1] == 1:
        # Qhull needs two dimensions; an interval's end points are its tightest rows.
        a = A[:, 0]
        return np.array([[np.max(b[a < 0] / a[a < 0])], [np.min(b[a > 0] / a[a > 0])]])
    halfspaces = np.hstack([A, -b[:, None]])
    try:
        return HalfspaceIntersection(halfspaces, centre).intersections
    except QhullError:
        # Nearly coincident facets defeat Qhull's exact merging; joggling moves the vertices by
        # ~1e-11, far below the tolerances that use them, and always succeeds.
        return HalfspaceIntersection(halfspaces, centre, qhull_options="QJ").intersections


def _unique_points(points: np.ndarray, tight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points that coincide to TREE_VERTEX_TOL merged into one, their tight sets united.

    A degenerate vertex comes out of Qhull once per simplicial facet and out of :func:`_cut` once
    per edge that reaches it; without merging the copies would multiply at every level.
    """
    # A 1-D unique over a projection of the rounded points is much cheaper than a row-wise unique;
    # distinct grid points collide on it only with probability zero.
    keys = np.round(points / TREE_VERTEX_TOL) @ _HASH[: points.shape[1]]
    order = np.argsort(keys, kind="stable")
    keys = keys[order]
    starts = np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]]))
    if starts.size == points.shape[0]:
        return points, tight
    return points[order[starts]], np.logical_or.reduceat(tight[order], starts, axis=0)


def _edges(piece: _Piece, inner: np.ndarray, outer: np.ndarray) -> tuple[np.ndarray, bool]:
    """Which of the point pairs (inner[i], outer[i]), each sharing ≥ nθ − 1 tight rows, span an edge,
    and whether a rank test was needed.

    Two vertices of a polytope in R^n are joined by an edge exactly when their common tight rows have
    rank n − 1. A vertex with exactly n tight rows (a simple one) has them independent, so any n − 1
    of them are too: a pair with a simple end needs no rank test. That settles most pairs, and, more
    importantly, it settles them without a numerical rank: the solver's regions have facets at angles
    of 1e-6 and less, whose Gram eigenvalues (~1e-12 and below) come close to the rounding of dependent
    rows' (~1e-16). Only pairs of two degenerate points get the test, against TREE_EDGE_RANK_TOL just
    above that rounding, so that it errs towards "edge": a non-edge only adds a
    boundary point that is no vertex, which is harmless, as the points are only used for the extremes
    of linear functions over the piece; a missed edge loses a vertex, and with it a part of the piece.
    """
    n = piece.A.shape[1]
    edge = np.ones(inner.size, dtype=bool)
    if n == 1:
        return edge, False
    doubt = np.flatnonzero((piece.tight[inner].sum(axis=1) > n) & (piece.tight[outer].sum(axis=1) > n))
    if doubt.size:
        edge[doubt] = _shared_rank_full(piece.A, piece.tight, inner[doubt], outer[doubt], TREE_EDGE_RANK_TOL)
    return edge, bool(doubt.size)


@numba.njit(cache=True)
def _shared_counts(tight: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Number of tight rows shared by points first[i] and second[j], (first × second).

    Compiled over the rows each point is tight on (a few more than nθ of the piece's rows), on one
    thread: as a float32 matrix product it went to OpenBLAS threads, which a loaded machine stalls.
    """
    n_rows = tight.shape[1]
    # Row lists of the second points, and for each row the first points tight on it.
    count = np.zeros((first.size, second.size), dtype=np.int32)
    members = np.zeros(n_rows + 1, dtype=np.int64)
    for i in range(first.size):
        for r in range(n_rows):
            if tight[first[i], r]:
                members[r + 1] += 1
    for r in range(n_rows):
        members[r + 1] += members[r]
    fill = members[:-1].copy()
    holders = np.empty(members[n_rows], dtype=np.int64)
    for i in range(first.size):
        for r in range(n_rows):
            if tight[first[i], r]:
                holders[fill[r]] = i
                fill[r] += 1
    for j in range(second.size):
        for r in range(n_rows):
            if tight[second[j], r]:
                for h in range(members[r], members[r + 1]):
                    count[holders[h], j] += 1
    return count


@numba.njit(cache=True)
def _shared_rank_full(A: np.ndarray, tight: np.ndarray, first: np.ndarray, second: np.ndarray,
                      tol: float) -> np.ndarray:
    """Whether the rows S tight at both first[k] and second[k] have rank ≥ nθ − 1, for every k.

    rank(A_S) ≥ n − 1 exactly when the Gram matrix G = A_Sᵀ A_S has at most one zero eigenvalue. G
    is reduced by n − 2 steps of Cholesky with diagonal pivoting; the 2 × 2 Schur complement C left
    over has λ_max(C) ≥ λ_2(G) (the Schur complement's ascending eigenvalues bound G's from above),
    and every pivot on the way is ≥ λ_2(G)/n. So "λ_max(C) > tol, no pivot ≤ tol/n" says "rank
    n − 1" whenever λ_2(G) > tol does, erring towards an edge as :func:`_edges` wants, at ~0.2 µs per
    pair where LAPACK's batched eigvalsh took ~3 µs (a third of the build time on MPQP1 #4).
    """
    n = A.shape[1]
    full = np.empty(first.size, dtype=np.bool_)
    G = np.empty((n, n))
    order = np.empty(n, dtype=np.int64)
    for k in range(first.size):
        G[:] = 0.0
        for r in range(A.shape[0]):
            if tight[first[k], r] and tight[second[k], r]:
                for p in range(n):
                    for q in range(n):
                        G[p, q] += A[r, p] * A[r, q]
        for p in range(n):
            order[p] = p
        ok = True
        for step in range(n - 2):
            best = step
            for t in range(step + 1, n):
                if G[order[t], order[t]] > G[order[best], order[best]]:
                    best = t
            order[step], order[best] = order[best], order[step]
            pivot_row = order[step]
            pivot = G[pivot_row, pivot_row]
            if pivot <= tol / n:
                ok = False
                break
            for t in range(step + 1, n):
                factor = G[order[t], pivot_row] / pivot
                for u in range(step + 1, n):
                    G[order[t], order[u]] -= factor * G[pivot_row, order[u]]
        if ok:
            x, y = order[n - 2], order[n - 1]
            half_trace = 0.5 * (G[x, x] + G[y, y])
            half_gap = 0.5 * (G[x, x] - G[y, y])
            ok = half_trace + np.sqrt(half_gap * half_gap + G[x, y] * G[y, x]) > tol
        full[k] = ok
    return full


def _cut(piece: _Piece, a: np.ndarray, c: float) -> tuple[_Piece | None, _Piece | None]:
    """piece ∩ {aᵀs ≤ c} and piece ∩ {aᵀs ≥ c}, each None when it has no interior.

    The new vertices are found without vertex enumeration: each part keeps the old vertices on its
    side and those on the plane, and gains the crossings of the plane with the edges between vertices
    on opposite sides (see :func:`_edges`); both parts share the crossings, so they are found once.
    """
    slack = piece.vertices @ a - c
    below = slack < -TREE_VERTEX_TOL
    above = slack > TREE_VERTEX_TOL
    on = ~(below | above)
    i, j = np.nonzero(_shared_counts(piece.tight, np.flatnonzero(below), np.flatnonzero(above)) >= a.size - 1)
    inner, outer = np.flatnonzero(below)[i], np.flatnonzero(above)[j]
    edge, tested = _edges(piece, inner, outer)
    inner, outer = inner[edge], outer[edge]
    weight = (slack[inner] / (slack[inner] - slack[outer]))[:, None]
    crossings = piece.vertices[inner] + weight * (piece.vertices[outer] - piece.vertices[inner])
    plane_points = np.concatenate((piece.vertices[on], crossings))
    plane_tight = np.concatenate((piece.tight[on], piece.tight[inner] & piece.tight[outer]))
    # Two edges meet at most in a common end, and every crossing lies strictly inside its edge: the
    # points are distinct unless a pair spans no edge, which only the rank test lets through.
    return (
        _part(piece, a, c, -float(slack.min()), below, plane_points, plane_tight, tested),
        _part(piece, -a, -c, float(slack.max()), above, plane_points, plane_tight, tested),
    )


def _part(piece: _Piece, a: np.ndarray, c: float, depth: float, inside: np.ndarray,
          plane_points: np.ndarray, plane_tight: np.ndarray, merge: bool) -> _Piece | None:
    """The part of ``piece`` in {aᵀs ≤ c}: its vertices strictly ``inside`` and the points on the
    plane (coincident ones merged if ``merge``), ``depth`` the farthest a vertex lies inside; None when
    the part has no interior."""
    if depth <= RADIUS_TOL:
        # The part lies within a slab of width `depth` along a, so no ball of radius RADIUS_TOL fits.
        return None
    A = np.concatenate((piece.A, a[None, :]))
    b = np.concatenate((piece.b, [c]))
    if depth <= TREE_CLIP_LP_DEPTH:
        # A shallow cap may be a sliver in every direction: the Chebyshev LP settles it.
        _, radius = chebyshev(A, b)
        if radius <= RADIUS_TOL:
            return None
    points = np.concatenate((piece.vertices[inside], plane_points))
    on_plane = np.zeros((points.shape[0], 1), dtype=bool)
    on_plane[points.shape[0] - plane_points.shape[0]:] = True
    tight = np.concatenate((np.concatenate((piece.tight[inside], plane_tight)), on_plane), axis=1)
    if merge:
        points, tight = _unique_points(points, tight)
    enumerated = piece.enumerated
    if points.shape[0] > TREE_REENUMERATE_GROWTH * enumerated:
        # Where the region's rows are nearly dependent, "tight to 1e-9" does not put a point on their
        # common face, and pairs that share tight rows but span no edge add boundary points that are
        # no vertices; clip after clip they multiply (MPQP1 #12: 1626 points for 61 vertices). Qhull
        # then enumerates the vertices afresh, around the Chebyshev centre.
        centre, radius = chebyshev(A, b)
        if centre is None or radius <= RADIUS_TOL:
            return None
        points, tight = _enumerated(A, b, centre)
        enumerated = points.shape[0]
    # A part reaches no side of a plane that the whole piece does not; where the piece reached both,
    # the part is tested afresh.
    sides = np.where(piece.sides == _LEFT | _RIGHT, 0, piece.sides).astype(np.int8)
    return _Piece(piece.region, piece.law, A, b, points, tight, piece.planes, enumerated, sides)


def _canonical_planes(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct hyperplanes among unit rows (A, b), identifying aᵀs = c with −aᵀs = −c.

    Returns the planes' normals and offsets and, for every input row, the index of its plane.
    """
    ntheta = A.shape[1]
    # The sign is fixed by the first coefficient of magnitude ≥ 1/(2√nθ); a unit normal always has one,
    # and the threshold keeps near-zero coefficients, whose sign is noise, from deciding.
    pivot = np.argmax(np.abs(A) >= 0.5 / np.sqrt(ntheta), axis=1)
    sign = np.sign(A[np.arange(A.shape[0]), pivot])
    stacked = np.hstack([A, b[:, None]]) * sign[:, None]
    keys = np.round(stacked / TREE_PLANE_TOL)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    planes = stacked[first]
    return planes[:, :ntheta], planes[:, ntheta], inverse.reshape(-1)


@dataclass(frozen=True)
class _Split:
    plane: int
    left: list[_Piece]
    right: list[_Piece]


def _balance(left: np.ndarray, right: np.ndarray, law_starts: np.ndarray) -> tuple[np.ndarray, ...]:
    """For (candidates × pieces) side masks: the larger law count of the two sides, the larger piece
    count, and the number of pieces on both sides; invalid candidates (a side empty) score the maximum.

    The masks are candidate-major because numpy's reduceat along the last, contiguous axis is an order
    of magnitude faster than along the first (0.013 against 0.146 s at the root of EMPSC N_p = 8)."""
    valid = left.any(axis=1) & right.any(axis=1)
    laws_left = np.logical_or.reduceat(left, law_starts, axis=1).sum(axis=1)
    laws_right = np.logical_or.reduceat(right, law_starts, axis=1).sum(axis=1)
    worst = np.where(valid, np.maximum(laws_left, laws_right), np.iinfo(np.int64).max)
    # When many regions share few laws, the law counts tie over many planes; balancing the pieces
    # then keeps the depth logarithmic in the regions instead of peeling one region at a time.
    worst_pieces = np.maximum(left.sum(axis=1), right.sum(axis=1))
    return worst, worst_pieces, (left & right).sum(axis=1), valid


def _score(pieces: list[_Piece], candidates: np.ndarray, normals: np.ndarray,
           offsets: np.ndarray) -> tuple[int, np.ndarray]:
    """The candidate plane that minimises the larger number of distinct laws on a side, then the
    larger number of pieces on a side, then the straddling pieces, −1 when no candidate has pieces on
    both sides; and for each piece whether it reaches the plane's left and right sides, (2, pieces)."""
    if candidates.size == 0:
        return -1, np.zeros((2, len(pieces)), dtype=bool)
    laws = np.array([p.law for p in pieces])
    law_starts = np.flatnonzero(np.concatenate([[True], laws[1:] != laws[:-1]]))
    means = np.array([p.mean for p in pieces])
    if candidates.size > _SCORED_CANDIDATES:
        # The exact score costs (all vertices × candidates); a proxy that puts each piece on the side
        # of its vertex mean costs (pieces × candidates) and picks the few worth scoring exactly.
        below = normals[candidates] @ means.T <= offsets[candidates, None]
        worst, worst_pieces, _, valid = _balance(below, ~below, law_starts)
        if valid.any():
            order = np.lexsort((candidates, worst_pieces, worst))[:_SCORED_CANDIDATES]
            candidates = candidates[np.sort(order)]
    vertices = np.concatenate([p.vertices for p in pieces])
    bounds = np.concatenate([[0], np.cumsum([p.vertices.shape[0] for p in pieces])])
    radii = np.array([p.radius for p in pieces])
    sides = np.stack([p.sides[candidates] for p in pieces], axis=1)
    _reach(normals, offsets, candidates, vertices, bounds, means, radii, TREE_VERTEX_TOL, sides)
    for piece, known in zip(pieces, sides.T, strict=True):
        piece.sides[candidates] = known
    left, right = (sides & _LEFT) != 0, (sides & _RIGHT) != 0
    worst, worst_pieces, straddling, valid = _balance(left, right, law_starts)
    i = int(np.lexsort((candidates, straddling, worst_pieces, worst))[0])
    if not valid[i]:
        return -1, np.zeros((2, len(pieces)), dtype=bool)
    return int(candidates[i]), np.stack([left[i], right[i]])


@numba.njit(cache=True)
def _reach(normals: np.ndarray, offsets: np.ndarray, candidates: np.ndarray, vertices: np.ndarray,
           bounds: np.ndarray, means: np.ndarray, radii: np.ndarray, tol: float, sides: np.ndarray) -> None:
    """Fill the unknown (0) entries of ``sides`` (candidates × pieces): for candidate plane c and piece
    p (vertices[bounds[p]:bounds[p + 1]], within ``radii[p]`` of ``means[p]``), _RIGHT when p has a
    vertex with slack above tol, and _LEFT when it has one below −tol or none to the right.

    A compiled loop rather than a (candidates × vertices) matrix product: a piece whose ball lies
    clear of the plane is settled without its vertices, the vertex loop stops once both sides are
    seen, and it runs on one thread, where the product went to OpenBLAS threads that, on a loaded
    2-core machine, made the whole build 5× slower (MPQP1 #69: 4.1 against 20.7 s).
    """
    for i in range(candidates.size):
        a = normals[candidates[i]]
        c = offsets[candidates[i]]
        for p in range(bounds.size - 1):
            if sides[i, p] != 0:
                continue
            centre = -c
            for j in range(a.size):
                centre += a[j] * means[p, j]
            # Unit normals: every vertex's slack lies within radii[p] of the mean's; the margin
            # covers the rounding of the two sums.
            reach = radii[p] + tol
            if centre - reach > tol:
                sides[i, p] = _RIGHT
                continue
            if centre + reach < -tol:
                sides[i, p] = _LEFT
                continue
            below = above = False
            for v in range(bounds[p], bounds[p + 1]):
                slack = -c
                for j in range(a.size):
                    slack += a[j] * vertices[v, j]
                if slack < -tol:
                    below = True
                elif slack > tol:
                    above = True
                if below and above:
                    break
            sides[i, p] = (_RIGHT if above else 0) | (_LEFT if below or not above else 0)


def _split(pieces: list[_Piece], plane: int, sides: np.ndarray, normals: np.ndarray,
           offsets: np.ndarray) -> _Split:
    """The pieces on each side of the plane, by the sides :func:`_score` found for each."""
    a, c = normals[plane], offsets[plane]
    left: list[_Piece] = []
    right: list[_Piece] = []
    for piece, reaches_left, reaches_right in zip(pieces, *sides.tolist(), strict=True):
        if not reaches_right:
            left.append(piece)
        elif not reaches_left:
            right.append(piece)
        else:
            # Vertices strictly on both sides: the piece is cut, and a part dropped if a sliver.
            for side, part in zip((left, right), _cut(piece, a, c), strict=True):
                if part is not None:
                    side.append(part)
    return _Split(plane, left, right)


def _scaling(vertices: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Centre and half-widths of the bounding box of all regions: θ = centre + half · s, s ∈ [-1, 1]^nθ."""
    stacked = np.vstack(vertices)
    lo, hi = stacked.min(axis=0), stacked.max(axis=0)
    half = 0.5 * (hi - lo)
    return 0.5 * (hi + lo), np.where(half > 0, half, 1.0)


def _region_interior_point(A: np.ndarray, b: np.ndarray, index: int, hint: np.ndarray | None) -> np.ndarray:
    if hint is not None:
        hint = np.asarray(hint, dtype=float).reshape(-1)
        if np.all(A @ hint < b):
            return hint
    An, bn, consistent = normalise(A, b)
    centre, radius = chebyshev(An, bn)
    if not consistent or centre is None or radius <= 0:
        raise ValueError(f"region {index} has an empty interior")
    return centre


def _settle(pieces: list[_Piece]) -> list[_Piece]:
    """The pieces with interior (Chebyshev radius above RADIUS_TOL), their vertices enumerated by Qhull."""
    settled = []
    for piece in pieces:
        centre, radius = chebyshev(piece.A, piece.b)
        if centre is not None and radius > RADIUS_TOL:
            vertices, tight = _enumerated(piece.A, piece.b, centre)
            settled.append(_Piece(piece.region, piece.law, piece.A, piece.b, vertices, tight, piece.planes,
                                  vertices.shape[0], np.zeros_like(piece.sides)))
    return settled


def _overlap_law(pieces: list[_Piece]) -> int:
    """The law of a cell that no facet splits although its (settled) pieces have several laws.

    Then the pieces overlap. Where two regions' copies of a shared facet differ in the last digits,
    the overlap is thin, and the laws agree there to that accuracy, the optimiser being continuous: the
    law of the thickest piece serves. A thicker overlap (Chebyshev radius of an intersection above
    TREE_OVERLAP_RADIUS) means the regions do not form a partition, and is an error.
    """
    radius = [chebyshev(p.A, p.b)[1] for p in pieces]
    for i, j in itertools.combinations(range(len(pieces)), 2):
        first, second = pieces[i], pieces[j]
        if first.law == second.law:
            continue
        _, overlap = chebyshev(np.vstack([first.A, second.A]), np.concatenate([first.b, second.b]))
        if overlap > TREE_OVERLAP_RADIUS:
            raise ValueError(
                f"regions {first.region} and {second.region} (laws {first.law} and {second.law}) overlap "
                f"in a set of Chebyshev radius {overlap:.2g} (scaled units); the regions do not form a "
                "partition"
            )
    return pieces[int(np.argmax(radius))].law


def build_tree(
    region_A: Sequence[np.ndarray],
    region_b: Sequence[np.ndarray],
    law_of_region: np.ndarray,
    n_laws: int,
    *,
    centres: Sequence[np.ndarray] | None = None,
    feasible_set: tuple[np.ndarray, np.ndarray] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SearchTree:
    """Search tree locating the law of θ over a partition into bounded regions {θ : A_r θ ≤ b_r}.

    Parameters
    ----------
    region_A, region_b:
        Inequalities of each full-dimensional region, θ in original units, rows of any norm.
        The regions must not overlap in their interiors.
    law_of_region:
        Index in [0, n_laws) of the applied law of each region.
    n_laws:
        Number of distinct laws.
    centres:
        Optionally a point strictly inside each region (the solver's Chebyshev centres); it saves one
        LP per region. A point that is not strictly inside is ignored.
    feasible_set:
        Optionally (A_F, bound_F), the feasible set with its slack already added to b_F. Its rows on
        more than one coordinate are then tested in the tree, below each leaf only those relevant to
        the leaf's cell (the rows that nθ vertices of one of its pieces lie on: every facet of cell ∩ F
        that is a row of F is covered by facets of the pieces), each as a node whose right child is the
        leaf of law ``n_laws``, "outside". This replaces a test of all of F's rows by a few tests per
        point. Single-coordinate rows (the box) are left to the evaluators, where they are cheap.
    progress:
        Called as ``progress(nodes_done, nodes_open)`` after every node (internal or leaf).

    Raises
    ------
    ValueError
        When the inputs are inconsistent, a region is empty, or regions of different laws overlap so
        that no facet hyperplane separates them.
    """
    law_of_region = np.asarray(law_of_region, dtype=np.int64).reshape(-1)
    n_regions = len(region_A)
    if n_regions == 0 or len(region_b) != n_regions or law_of_region.size != n_regions:
        raise ValueError("region_A, region_b and law_of_region must have the same, non-zero length")
    if law_of_region.min() < 0 or law_of_region.max() >= n_laws:
        raise ValueError(f"law_of_region must lie in [0, {n_laws})")
    As = [np.atleast_2d(np.asarray(A, dtype=float)) for A in region_A]
    bs = [np.asarray(b, dtype=float).reshape(-1) for b in region_b]
    ntheta = As[0].shape[1]
    if centres is not None and len(centres) != n_regions:
        raise ValueError("centres must give one point per region")
    hints = [None] * n_regions if centres is None else centres
    interior = [
        _region_interior_point(A, b, r, hint)
        for r, (A, b, hint) in enumerate(zip(As, bs, hints, strict=True))
    ]
    centre, half = _scaling(
        [_polytope_vertices(A, b, x) for A, b, x in zip(As, bs, interior, strict=True)]
    )

    # Vertices again in the scaled coordinates, where Qhull sees a well-conditioned polytope whatever
    # the units of θ.
    scaled = [normalise(A * half, b - A @ centre)[:2] for A, b in zip(As, bs, strict=True)]
    row_counts = [A.shape[0] for A, _ in scaled]
    normals, offsets, plane_of_row = _canonical_planes(
        np.vstack([A for A, _ in scaled]), np.concatenate([b for _, b in scaled])
    )
    bounds = np.concatenate([[0], np.cumsum(row_counts)])
    pieces = []
    for r, (A, b) in enumerate(scaled):
        vertices, tight = _enumerated(A, b, (interior[r] - centre) / half)
        # A facet holds at least nθ vertices; redundant rows (touching at most a lower face) are
        # dropped from the candidates, which the solver's irredundant regions never have anyway.
        on_row = np.abs(vertices @ A.T - b) <= RADIUS_TOL
        facet = np.count_nonzero(on_row, axis=0) >= ntheta
        planes = np.unique(plane_of_row[bounds[r]:bounds[r + 1]][facet])
        pieces.append(_Piece(r, int(law_of_region[r]), A, b, vertices, tight, planes, len(vertices),
                             np.zeros(normals.shape[0], dtype=np.int8)))
    # Wherever two laws meet in a cell they meet across a facet shared by regions of the two laws,
    # and it has pieces on both of its sides; so those facets are scored first, and the others (on
    # the boundary of F, between regions of one law) only where none of them splits the cell, which
    # happens when the solver's two copies of a shared facet differ in the last digits.
    plane_laws: dict[int, set[int]] = {}
    for piece in pieces:
        for plane in piece.planes.tolist():
            plane_laws.setdefault(plane, set()).add(piece.law)
    separating = np.zeros(normals.shape[0], dtype=bool)
    separating[[plane for plane, laws in plane_laws.items() if len(laws) > 1]] = True

    node_normal: list[np.ndarray] = []
    node_offset: list[float] = []
    children: list[list[int]] = []
    if feasible_set is not None:
        F_A = np.atleast_2d(np.asarray(feasible_set[0], dtype=float))
        F_bound = np.asarray(feasible_set[1], dtype=float).reshape(-1)
        _, _, rows_A, rows_bound = split_bounds(F_A, F_bound)
        row_norms = np.linalg.norm(rows_A, axis=1)
        rows_A, rows_bound = rows_A / row_norms[:, None], rows_bound / row_norms
        # The same rows in the scaled coordinates of the pieces, to find those a piece vertex lies on.
        scaled_A, scaled_bound, _ = normalise(rows_A * half, rows_bound - rows_A @ centre)

    def leaf(pieces_here: list[_Piece], law: int, slot: list[int], side: int) -> int:
        """Attach the leaf of ``law`` (behind the chain of F's relevant rows); returns the chain length."""
        if feasible_set is None or rows_bound.size == 0:
            slot[side] = _leaf(law)
            return 0
        # A facet of cell ∩ F on row i is covered by facets of pieces, and a facet holds ≥ nθ vertices.
        relevant = np.flatnonzero(np.any([
            np.count_nonzero(np.abs(p.vertices @ scaled_A.T - scaled_bound) <= TREE_FEASIBLE_ROW_TOL,
                             axis=0) >= ntheta
            for p in pieces_here
        ], axis=0))
        for row in relevant.tolist():
            slot[side] = len(node_normal)
            node_normal.append(rows_A[row])
            node_offset.append(float(rows_bound[row]))
            slot, side = [0, _leaf(n_laws)], 0
            children.append(slot)
        slot[side] = _leaf(law)
        return int(relevant.size)
    root = [0]
    depth = 0
    done = 0
    # (pieces, planes used on the path, parent's child slot, its side, depth of this node, whether
    # the pieces were enumerated afresh because no facet split them)
    stack: list[tuple[list[_Piece], frozenset[int], list[int], int, int, bool]] = [
        (pieces, frozenset(), root, 0, 0, False)
    ]
    while stack:
        node_pieces, used, slot, side, level, settled = stack.pop()
        node_pieces.sort(key=lambda p: p.law)
        laws = {p.law for p in node_pieces}
        plane = -1
        if len(laws) > 1:
            # A mask over all planes: cheaper than sorting the pieces' planes for np.unique/setdiff1d.
            is_candidate = np.zeros(normals.shape[0], dtype=bool)
            is_candidate[np.concatenate([p.planes for p in node_pieces])] = True
            is_candidate[list(used)] = False
            candidates = np.flatnonzero(is_candidate)
            plane, sides = _score(node_pieces, candidates[separating[candidates]], normals, offsets)
            if plane < 0:
                plane, sides = _score(node_pieces, candidates[~separating[candidates]], normals, offsets)
            if plane < 0 and not settled:
                # No facet splits the cell, so by their points every piece lies inside every other.
                # Pieces of a partition cannot, unless their points are wrong or a piece is a sliver
                # that no clip has found thin: so the pieces are enumerated afresh, by LP and Qhull,
                # the slivers dropped, and the cell tried again.
                stack.append((_settle(node_pieces) or node_pieces[:1], used, slot, side, level, True))
                continue
            if plane < 0:
                laws = {_overlap_law(node_pieces)}
        if plane < 0:
            depth = max(depth, level + leaf(node_pieces, min(laws), slot, side))
        else:
            split = _split(node_pieces, plane, sides, normals, offsets)
            if not split.left or not split.right:
                # Only slivers crossed the plane: the cell does not really split, so retry without it.
                stack.append((split.left or split.right, used | {plane}, slot, side, level, settled))
                continue
            node = len(node_normal)
            slot[side] = node
            # Back to θ units:  aᵀ(θ − centre)/half ≤ c  ⇔  (a/half)ᵀθ ≤ c + (a/half)ᵀcentre.
            a_theta = normals[plane] / half
            scale = np.linalg.norm(a_theta)
            node_normal.append(a_theta / scale)
            node_offset.append(float((offsets[plane] + a_theta @ centre) / scale))
            pair = [0, 0]
            children.append(pair)
            used_here = used | {plane}
            stack.append((split.right, used_here, pair, 1, level + 1, False))
            stack.append((split.left, used_here, pair, 0, level + 1, False))
        done += 1
        if progress is not None:
            progress(done, len(stack))

    pairs = np.array(children, dtype=np.int64).reshape(-1, 2)
    return SearchTree(
        normal=np.array(node_normal, dtype=float).reshape(-1, ntheta),
        offset=np.array(node_offset, dtype=float),
        left=pairs[:, 0],
        right=pairs[:, 1],
        root=root[0],
        depth=depth,
        outside=None if feasible_set is None else n_laws,
    )


# ----------------------------------------------------------------------------------------------------
# Evaluation
# ----------------------------------------------------------------------------------------------------


def law_arrays(
    tree: SearchTree, laws_K: np.ndarray, laws_k: np.ndarray, A_F: np.ndarray, b_F: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The laws and the feasible set as float arrays, checked against the tree's nθ and leaves.

    Raises ValueError unless laws_K is (n_laws, n_out, nθ), laws_k (n_laws, n_out), A_F (m ≥ 1, nθ),
    b_F (m,), and every leaf of the tree names one of the n_laws laws.
    """
    K = np.asarray(laws_K, dtype=float)
    k = np.asarray(laws_k, dtype=float)
    A_F = np.atleast_2d(np.asarray(A_F, dtype=float))
    b_F = np.asarray(b_F, dtype=float).reshape(-1)
    if K.ndim != 3 or K.shape[2] != tree.ntheta or k.shape != K.shape[:2]:
        raise ValueError("laws_K must be (n_laws, n_out, nθ) and laws_k (n_laws, n_out)")
    if A_F.shape != (b_F.size, tree.ntheta) or b_F.size == 0:
        raise ValueError("A_F must be (m, nθ) with m ≥ 1 rows and b_F of length m")
    if tree.outside is not None and tree.outside != K.shape[0]:
        raise ValueError(f"the tree marks 'outside' as law {tree.outside}, not n_laws = {K.shape[0]}")
    if np.concatenate([tree.left, tree.right, [tree.root]]).min() < -K.shape[0] - (tree.outside is not None):
        raise ValueError(f"the tree refers to a law beyond the {K.shape[0]} given")
    return K, k, A_F, b_F


def split_bounds(
    A: np.ndarray, bound: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """{θ : A θ ≤ bound} as per-coordinate bounds  lower ≤ θ ≤ upper  and the remaining general rows.

    Rows with one non-zero coefficient bound one coordinate; folded into one interval per coordinate
    they cost two comparisons instead of a dot product each (about half of F is the parameter box).
    Coordinates without such a row get infinite bounds. Returns (lower, upper, A_general, b_general).
    """
    support = np.count_nonzero(A, axis=1)
    lower, upper = np.full(A.shape[1], -np.inf), np.full(A.shape[1], np.inf)
    for row, value in zip(A[support == 1], bound[support == 1], strict=True):
        i = int(np.flatnonzero(row)[0])
        if row[i] > 0:
            upper[i] = min(upper[i], value / row[i])
        else:
            lower[i] = max(lower[i], value / row[i])
    general = support > 1
    return lower, upper, A[general], bound[general]


def point_evaluator(
    tree: SearchTree, laws_K: np.ndarray, laws_k: np.ndarray, A_F: np.ndarray, bound_F: np.ndarray
) -> Callable[[Sequence[float]], list[float] | None]:
    """The single-point law  θ ↦ [u_1, …, u_n_out]  (None when A_F θ ≤ bound_F fails), in pure Python.

    ``bound_F`` is b_F plus whatever slack the caller allows. θ must be a sequence of nθ Python floats
    (``ndarray.tolist()``); a NaN entry counts as outside. Like the tree descent, the function is
    generated for nθ so that every dot product is one unrolled expression over local variables: per
    call it allocates the result list and nothing else.
    """
    K, k, A_F, bound_F = law_arrays(tree, laws_K, laws_k, A_F, bound_F)
    ntheta = tree.ntheta
    coords, names, dot = _unrolled(ntheta)
    # Law j as a tuple of output rows (k_i, K_i1, …, K_inθ).
    laws = tuple(
        tuple((float(k[j, i]), *K[j, i].tolist()) for i in range(K.shape[1])) for j in range(K.shape[0])
    )
    lower, upper, general_A, general_bound = split_bounds(A_F, bound_F)
    intervals = [
        f"{float(lower[i])!r} <= t{i}" if upper[i] == np.inf else
        f"t{i} <= {float(upper[i])!r}" if lower[i] == -np.inf else
        f"{float(lower[i])!r} <= t{i} <= {float(upper[i])!r}"
        for i in range(ntheta) if np.isfinite(lower[i]) or np.isfinite(upper[i])
    ]
    box = f"    if not ({' and '.join(intervals)}):\n        return None\n" if intervals else ""
    # A tree that tests F's general rows itself needs them no more here.
    feasible = () if tree.outside is not None else tuple(
        (*row, c) for row, c in zip(general_A.tolist(), general_bound.tolist(), strict=True)
    )
    outside = (
        f"    if node == {_leaf(tree.outside)}:\n        return None\n" if tree.outside is not None else ""
    )
    def leaf_source(law: int) -> str:
        if law == tree.outside:
            return "return None"
        return "return [" + ", ".join(_affine(K[law, i].tolist(), k[law, i]) for i in range(K.shape[1])) + "]"

    nested = _branches(tree, leaf_source)
    head = "def f(theta):\n" f"    {coords}, = theta\n" + box
    if nested is not None:
        rows = [f"{_affine(row[:ntheta])} <= {row[ntheta]!r}" for row in feasible]
        general = f"    if not ({' and '.join(rows)}):\n        return None\n" if rows else ""
        return _generated(head + general + nested, {})
    source = (
        head
        + f"    for {names}, c in feasible:\n"
        f"        if not {dot} <= c:\n"
        "            return None\n"
        + _descent(ntheta, tree.root)
        + outside
        + f"    return [b + {dot} for b, {names} in laws[-node - 1]]\n"
    )
    return _generated(source, {"nodes": tree._nodes, "feasible": feasible, "laws": laws})
