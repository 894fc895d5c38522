"""The explicit law: critical regions, merged applied laws, the feasible set and the search tree."""

from __future__ import annotations

import functools
import math
import operator
import pathlib
import time
from collections.abc import Callable, Sequence

import numba
import numpy as np

from ._settings import LAW_MERGE_TOL, MEMBERSHIP_TOL
from .codegen import FeasibleSetTest, export_c, python_evaluator, python_source
from .problem import MPQP
from .region import CriticalRegion, RegionTable
from .tree import SearchTree, build_tree

#: Version of the law file written by :meth:`ExplicitLaw.to_dict`.
LAW_FORMAT_VERSION = 1
#: Points evaluated together by :meth:`ExplicitLaw.evaluate`, so that its temporaries stay in cache.
_BATCH_CHUNK = 32_768


def merge_laws(K: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group identical affine laws u = K_i θ + k_i (to ``LAW_MERGE_TOL`` relative).

    Each law joins the nearest earlier representative (max-abs distance, the first on a tie) when
    that is within the tolerance, and becomes a representative otherwise. Returns (K_laws, k_laws,
    law_of_region) with the laws in order of first appearance.

    Only representatives whose projection on a fixed weight vector w (|w|₁ = 1) lies within the
    tolerance of the law's can be within it, as |wᵀ(x − y)| ≤ max|x − y|; they are found in buckets of
    the projection one tolerance wide, so a law is compared with a few representatives instead of all
    (MPQP1 #25, 5433 distinct laws: 2.0 s comparing each with every earlier one). Buckets, where a
    sorted list of projections had cost an O(laws) insertion per law (MPQP1 #28: 81 473 laws, ~3 s).
    """
    stacked = np.concatenate([K.reshape(K.shape[0], -1), k.reshape(k.shape[0], -1)], axis=1).astype(float)
    scale = max(1.0, float(np.abs(stacked).max(initial=0.0)))
    tol = LAW_MERGE_TOL * scale
    weights = np.sqrt(np.arange(2, stacked.shape[1] + 2, dtype=float))
    projection = stacked @ (weights / weights.sum())
    law_of_region, representatives = _merge(stacked, projection, tol)
    return K[representatives], k[representatives], law_of_region


@numba.njit(cache=True)
def _merge(stacked: np.ndarray, projection: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Kernel of :func:`merge_laws` (compiled: a Python loop cost ~6 µs a law, MPQP1 #28 has 81 473):
    the law of each row of ``stacked`` and the rows that represent the laws. A bucket's laws are a
    chain through ``next_in_bucket``, from its newest."""
    n = stacked.shape[0]
    law_of_region = np.empty(n, np.int64)
    representatives = np.empty(n, np.int64)
    next_in_bucket = np.empty(n, np.int64)
    newest = numba.typed.Dict.empty(numba.types.int64, numba.types.int64)
    laws = 0
    for i in range(n):
        key = projection[i]
        best, best_distance = -1, np.inf
        for bucket in range(math.floor((key - tol) / tol), math.floor((key + tol) / tol) + 1):
            j = newest[bucket] if bucket in newest else -1
            while j >= 0:
                if key - tol <= projection[representatives[j]] <= key + tol:
                    distance = 0.0
                    for c in range(stacked.shape[1]):
                        distance = max(distance, abs(stacked[representatives[j], c] - stacked[i, c]))
                    if distance < best_distance or (distance == best_distance and j < best):
                        best, best_distance = j, distance
                j = next_in_bucket[j]
        if best >= 0 and best_distance <= tol:
            law_of_region[i] = best
            continue
        law_of_region[i] = laws
        representatives[laws] = i
        bucket = math.floor(key / tol)
        next_in_bucket[laws] = newest[bucket] if bucket in newest else -1
        newest[bucket] = laws
        laws += 1
    return law_of_region, representatives[:laws].copy()


def count_hyperplanes(regions: RegionTable) -> int:
    """Distinct hyperplanes among the facets of the regions (a shared facet counts once)."""
    rows = np.hstack([regions.A_r, regions.b_r[:, None]])
    rows = rows / np.linalg.norm(rows[:, :-1], axis=1, keepdims=True)
    # A facet seen from its two sides appears with opposite signs; fix the sign of the first non-zero entry.
    lead = np.argmax(np.abs(rows[:, :-1]) > 1e-12, axis=1)
    rows *= np.sign(rows[np.arange(rows.shape[0]), lead])[:, None]
    return int(np.unique(np.round(rows, 9), axis=0).shape[0])


class ExplicitLaw:
    """z*(θ) (or its selected outputs) as a piecewise-affine function over the feasible set 𝓕.

    Use :func:`services.explicit.solve` to build one, or :meth:`from_dict` to load one.
    ``regions`` holds the critical regions of the full optimiser; ``laws_K``, ``laws_k`` the distinct
    applied laws u = K_j θ + k_j over the ``outputs``; 𝓕 = {θ : A_F θ ≤ b_F}, whose rows have unit norm
    in the scaled parameter, so one tolerance (``MEMBERSHIP_TOL``) applies to every row.
    """

    def __init__(
        self,
        problem: MPQP,
        regions: RegionTable,
        outputs: tuple[int, ...],
        laws_K: np.ndarray,
        laws_k: np.ndarray,
        law_of_region: np.ndarray,
        A_F: np.ndarray,
        b_F: np.ndarray,
        tree: SearchTree | None,
        seconds: float,
    ) -> None:
        self.problem = problem
        self.regions = regions
        self.outputs = outputs
        self.laws_K = laws_K
        self.laws_k = laws_k
        self.law_of_region = law_of_region
        self.A_F = A_F
        self.b_F = b_F
        self.seconds = seconds
        self.tree_seconds = 0.0
        self._tree = tree

    @property
    def tree(self) -> SearchTree:
        """The point-location tree, built on first use: the partition is the solver's result, the tree
        an index over it, and its construction is timed separately (``tree_seconds``)."""
        if self._tree is None:
            started = time.perf_counter()
            region_A, region_b = self.regions.row_blocks()
            self._tree = build_tree(region_A, region_b, self.law_of_region, len(self.laws_K),
                                    centres=self.regions.centres)
            self.tree_seconds = time.perf_counter() - started
        return self._tree

    @classmethod
    def from_regions(
        cls,
        problem: MPQP,
        regions: RegionTable,
        outputs: tuple[int, ...],
        A_F: np.ndarray,
        b_F: np.ndarray,
        seconds: float,
    ) -> ExplicitLaw:
        """Merge the applied laws of ``regions``; the search tree follows on first use."""
        laws_K, laws_k, law_of_region = merge_laws(regions.K[:, list(outputs)], regions.k[:, list(outputs)])
        return cls(problem, regions, outputs, laws_K, laws_k, law_of_region, A_F, b_F, None, seconds)

    # -- statistics ----------------------------------------------------------------------------
    @property
    def n_regions(self) -> int:
        """Critical regions of the full optimiser z*(θ)."""
        return len(self.regions)

    @property
    def n_laws(self) -> int:
        """Distinct applied laws over ``outputs``."""
        return len(self.laws_K)

    @property
    def depth(self) -> int:
        """Depth of the binary search tree."""
        return self.tree.depth

    @property
    def n_hyperplanes(self) -> int:
        return count_hyperplanes(self.regions)

    def stats(self) -> dict[str, float | int]:
        return {
            "n_regions": self.n_regions,
            "n_laws": self.n_laws,
            "n_hyperplanes": self.n_hyperplanes,
            "depth": self.depth,
            "tree_nodes": self.tree.n_nodes,
            "tree_bytes": self.tree.nbytes,
            "seconds": self.seconds,
            "tree_seconds": self.tree_seconds,
        }

    # -- evaluation ----------------------------------------------------------------------------
    # The generated evaluator itself is what law(θ) calls, with no Python frame in between: the C
    # attrgetter hands it over (a ``def __call__`` that calls it costs 350 instructions more).
    __call__ = property(operator.attrgetter("_array_point"), doc="""\
        law(θ): the applied law at θ as a new 1-D array, or None when θ lies outside the feasible set
        𝓕 (or is not finite).

        The generated evaluator of :attr:`point`, filling an ndarray instead of a tuple. θ may be a
        list, a tuple or an ndarray of nθ numbers; another length raises ValueError.
        """)

    @functools.cached_property
    def point(self) -> Callable[[Sequence[float] | np.ndarray], tuple[float, ...] | None]:
        """The per-period fast path: a function θ ↦ (u_1, …, u_n_outputs) as a tuple of floats, or None
        when θ lies outside 𝓕 (or is not finite); θ a list, tuple or ndarray of nθ numbers.

        Python generated for this law and compiled on first use (under a second at N_p = 8): the box
        test, 𝓕's other rows, the tree as nested if/else and each law written out with its numbers as
        literals (:func:`~services.explicit.codegen.python_source`). A call allocates Python floats
        and the result tuple, nothing else. A θ of the wrong length raises ValueError.
        """
        return self._evaluator(as_array=False)

    @functools.cached_property
    def _array_point(self) -> Callable[[Sequence[float] | np.ndarray], np.ndarray | None]:
        return self._evaluator(as_array=True)

    def _evaluator(self, as_array: bool) -> Callable:
        return python_evaluator(python_source(self.tree, self.laws_K, self.laws_k, self.A_F,
                                              self.b_F + MEMBERSHIP_TOL, as_array=as_array))

    def evaluate(self, thetas: np.ndarray) -> np.ndarray:
        """(k, nθ) parameters → (k, n_outputs) applied laws, rows of NaN outside 𝓕 (or not finite)."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        if thetas.ndim != 2 or thetas.shape[1] != self.problem.ntheta:
            raise ValueError(f"thetas must have shape (k, {self.problem.ntheta}), got {thetas.shape}")
        out = np.full((thetas.shape[0], len(self.outputs)), np.nan)
        tree, feasible = self.tree, self._feasible
        for start in range(0, thetas.shape[0], _BATCH_CHUNK):
            block = thetas[start:start + _BATCH_CHUNK]
            inside = np.flatnonzero(feasible.contains(block))
            points = block[inside]
            law = tree.locate_batch(points)
            if tree.outside is not None:
                known = law != tree.outside
                inside, points, law = inside[known], points[known], law[known]
            out[start + inside] = np.einsum("kij,kj->ki", self.laws_K[law], points) + self.laws_k[law]
        return out

    @functools.cached_property
    def _feasible(self) -> FeasibleSetTest:
        return FeasibleSetTest.of(self.A_F, self.b_F + MEMBERSHIP_TOL, box_only=self.tree.outside is not None)

    def locate_region(self, theta: np.ndarray) -> int | None:
        """Index of a critical region containing θ (brute force, for tests and diagnostics)."""
        for i, r in enumerate(self.regions):
            if r.contains(theta, 1e-7):
                return i
        return None

    # -- export --------------------------------------------------------------------------------
    def export_c(self, folder: str | pathlib.Path, name: str = "controller",
                 float_type: str = "double") -> tuple[pathlib.Path, pathlib.Path]:
        """Write ``name.h`` and ``name.c`` (C99, no dynamic memory); returns their paths."""
        return export_c(folder, name, self.tree, self.laws_K, self.laws_k, self.A_F, self.b_F,
                        float_type=float_type)

    def plot(self, path: str | pathlib.Path, dims: tuple[int, int] = (0, 1),
             fixed: Sequence[float] | None = None, output: int = 0) -> pathlib.Path:
        """PNG of the partition over a 2-D slice of θ and of the applied output over it."""
        # matplotlib loads only here: a runtime that evaluates the law never pays for it at start-up.
        from .plot import plot_partition

        region_A, region_b = self.regions.row_blocks()
        return plot_partition(
            path,
            region_A,
            region_b,
            self.law_of_region,
            self.laws_K,
            self.laws_k,
            dims=dims,
            fixed=fixed,
            output=output,
        )

    def to_dict(self) -> dict:
        """The law file: plain JSON types only (schema in schemas/artefact/law.schema.json)."""
        p = self.problem
        return {
            "format_version": LAW_FORMAT_VERSION,
            "problem": {
                "H": p.H.tolist(), "f": p.f.tolist(), "F": p.F.tolist(),
                "A": p.A.tolist(), "b": p.b.tolist(), "B": p.B.tolist(),
                "theta_min": p.theta_min.tolist(), "theta_max": p.theta_max.tolist(),
                "A_theta": p.A_theta.tolist(), "b_theta": p.b_theta.tolist(),
            },
            "outputs": list(self.outputs),
            "feasible_set": {"A": self.A_F.tolist(), "b": self.b_F.tolist()},
            "laws": [{"K": K.tolist(), "k": k.tolist()}
                     for K, k in zip(self.laws_K, self.laws_k, strict=True)],
            "regions": [
                {
                    "A": r.A_r.tolist(), "b": r.b_r.tolist(), "active_set": list(r.active_set),
                    "K": r.K.tolist(), "k": r.k.tolist(), "L": r.L.tolist(), "l": r.l.tolist(),
                    "Q_v": r.Q_v.tolist(), "q_v": r.q_v.tolist(), "c_v": r.c_v,
                    "center": r.center.tolist(), "radius": r.radius, "law": int(j),
                }
                for r, j in zip(self.regions, self.law_of_region, strict=True)
            ],
            "tree": self.tree.to_dict(),
            "seconds": self.seconds,
        }

    @classmethod
    def from_dict(cls, data: dict) -> ExplicitLaw:
        """Inverse of :meth:`to_dict`."""
        if data.get("format_version") != LAW_FORMAT_VERSION:
            raise ValueError(f"unsupported law format version {data.get('format_version')!r}")
        pd = data["problem"]
        problem = MPQP(
            pd["H"], pd["f"], pd["F"], pd["A"], pd["b"], pd["B"], pd["theta_min"], pd["theta_max"],
            pd["A_theta"] if pd["A_theta"] else None, pd["b_theta"] if pd["A_theta"] else None,
        )
        n = problem.ntheta
        regions = RegionTable.of([
            CriticalRegion(
                np.array(r["A"], dtype=float).reshape(-1, n), np.array(r["b"], dtype=float),
                tuple(r["active_set"]), np.array(r["K"]), np.array(r["k"]),
                np.array(r["L"], dtype=float).reshape(-1, n), np.array(r["l"], dtype=float),
                np.array(r["Q_v"]), np.array(r["q_v"]), float(r["c_v"]), np.array(r["center"]),
                float(r["radius"]),
            )
            for r in data["regions"]
        ], n)
        law_of_region = np.array([r["law"] for r in data["regions"]], dtype=int)
        laws_K = np.array([law["K"] for law in data["laws"]], dtype=float)
        laws_k = np.array([law["k"] for law in data["laws"]], dtype=float)
        F = data["feasible_set"]
        return cls(problem, regions, tuple(data["outputs"]), laws_K, laws_k, law_of_region,
                   np.array(F["A"], dtype=float).reshape(-1, n), np.array(F["b"], dtype=float),
                   SearchTree.from_dict(data["tree"]), float(data["seconds"]))
