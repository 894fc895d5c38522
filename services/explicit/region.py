"""A critical region of an mp-QP: where one optimal active set holds, and the affine laws on it."""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import overload

import numpy as np


@dataclass(frozen=True)
class CriticalRegion:
    """One full-dimensional critical region  {θ : A_r θ ≤ b_r}  in the *original* θ units.

    Attributes
    ----------
    A_r, b_r:
        Irredundant inequalities of the region (parameter-set rows included where they are facets).
    active_set:
        Indices of the rows of A z ≤ b + Bθ that hold with equality (a linearly independent set).
    K, k:
        The optimiser z*(θ) = K θ + k, shape (nz, nθ) and (nz,).
    L, l:
        The multipliers of the active rows λ_A(θ) = L θ + l; the others are zero.
    Q_v, q_v, c_v:
        The value function J*(θ) = ½ θᵀ Q_v θ + q_vᵀ θ + c_v.
    center, radius:
        The Chebyshev centre and radius of the region (θ units, radius in scaled units).
    """

    A_r: np.ndarray
    b_r: np.ndarray
    active_set: tuple[int, ...]
    K: np.ndarray
    k: np.ndarray
    L: np.ndarray
    l: np.ndarray
    Q_v: np.ndarray
    q_v: np.ndarray
    c_v: float
    center: np.ndarray
    radius: float

    def contains(self, theta: np.ndarray, tol: float) -> bool:
        """True when A_r θ ≤ b_r + tol."""
        return bool(np.all(self.A_r @ theta <= self.b_r + tol))

    def optimiser(self, theta: np.ndarray) -> np.ndarray:
        """z*(θ) = K θ + k."""
        return self.K @ theta + self.k


class RegionTable(Sequence[CriticalRegion]):
    """The critical regions of a partition, held as stacked arrays; region i becomes a
    :class:`CriticalRegion` (views into them) only when it is asked for.

    A solve ends with its regions here, where building a record of a dozen array slices for each, from
    each region's own arrays, cost ~20 µs a region after the exploration (MPQP1 #28, 81 480 regions:
    1.6 s, against 0.36 s for this table).

    Attributes
    ----------
    A_r, b_r:
        Every region's inequalities, region after region; region i's rows end (exclusive) at
        ``row_ends[i]``.
    active_sets:
        The active set of each region.
    K, k:
        The optimisers, shape (R, nz, nθ) and (R, nz).
    L, l:
        The multipliers' laws, region after region (one row per active constraint).
    Q_v, q_v, c_v:
        The value functions, shape (R, nθ, nθ), (R, nθ) and (R,).
    centres, radii:
        The Chebyshev centres (R, nθ) and radii (R,).
    """

    def __init__(self, A_r: np.ndarray, b_r: np.ndarray, row_ends: np.ndarray,
                 active_sets: list[tuple[int, ...]], K: np.ndarray, k: np.ndarray, L: np.ndarray,
                 l: np.ndarray, Q_v: np.ndarray, q_v: np.ndarray, c_v: np.ndarray, centres: np.ndarray,
                 radii: np.ndarray) -> None:
        count = len(active_sets)
        shapes = {"row_ends": row_ends.shape[0], "K": K.shape[0], "k": k.shape[0], "Q_v": Q_v.shape[0],
                  "q_v": q_v.shape[0], "c_v": c_v.shape[0], "centres": centres.shape[0],
                  "radii": radii.shape[0]}
        wrong = {name: size for name, size in shapes.items() if size != count}
        if wrong:
            raise ValueError(f"{count} active sets, but regions per array differ: {wrong}")
        self.A_r, self.b_r, self.row_ends = A_r, b_r, row_ends
        self.active_sets = active_sets
        self.K, self.k, self.L, self.l = K, k, L, l
        self.Q_v, self.q_v, self.c_v = Q_v, q_v, c_v
        self.centres, self.radii = centres, radii
        self._row_starts = np.r_[0, row_ends[:-1]].astype(np.int64)
        multiplier_ends = np.cumsum([len(a) for a in active_sets], dtype=np.int64)
        self._multiplier_ends = multiplier_ends
        self._multiplier_starts = np.r_[0, multiplier_ends[:-1]].astype(np.int64)

    @classmethod
    def of(cls, regions: Sequence[CriticalRegion], ntheta: int) -> RegionTable:
        """The table of a sequence of regions (of ``ntheta`` parameters; the sequence may be empty)."""
        def stacked(arrays: list[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
            return np.stack(arrays) if arrays else np.empty((0, *shape))

        def joined(arrays: list[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
            return np.concatenate(arrays) if arrays else np.empty((0, *shape))

        nz = regions[0].K.shape[0] if regions else 0
        return cls(
            joined([r.A_r for r in regions], (ntheta,)), joined([r.b_r for r in regions], ()),
            np.cumsum([r.b_r.size for r in regions], dtype=np.int64), [r.active_set for r in regions],
            stacked([r.K for r in regions], (nz, ntheta)), stacked([r.k for r in regions], (nz,)),
            joined([r.L for r in regions], (ntheta,)), joined([r.l for r in regions], ()),
            stacked([r.Q_v for r in regions], (ntheta, ntheta)), stacked([r.q_v for r in regions], (ntheta,)),
            np.array([r.c_v for r in regions], dtype=float), stacked([r.center for r in regions], (ntheta,)),
            np.array([r.radius for r in regions], dtype=float),
        )

    def __len__(self) -> int:
        return len(self.active_sets)

    @overload
    def __getitem__(self, index: int) -> CriticalRegion: ...

    @overload
    def __getitem__(self, index: slice) -> list[CriticalRegion]: ...

    def __getitem__(self, index: int | slice) -> CriticalRegion | list[CriticalRegion]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        i = operator.index(index)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"region {index} of {len(self)}")
        rows = slice(self._row_starts[i], self.row_ends[i])
        multipliers = slice(self._multiplier_starts[i], self._multiplier_ends[i])
        return CriticalRegion(self.A_r[rows], self.b_r[rows], self.active_sets[i], self.K[i], self.k[i],
                              self.L[multipliers], self.l[multipliers], self.Q_v[i], self.q_v[i],
                              float(self.c_v[i]), self.centres[i], float(self.radii[i]))

    def row_blocks(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(A_r, b_r) of each region, as views, without building the regions."""
        if not len(self):
            return [], []
        cuts = self.row_ends[:-1]
        return np.split(self.A_r, cuts), np.split(self.b_r, cuts)
