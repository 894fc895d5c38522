"""PNG of a partition over a 2-D slice of θ, coloured by applied law, beside the applied output over it."""

from __future__ import annotations

import colorsys
import pathlib
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen before pyplot loads)
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.tri import Triangulation  # noqa: E402
from scipy.spatial import HalfspaceIntersection  # noqa: E402

from ._settings import RADIUS_TOL  # noqa: E402
from .polytope import chebyshev, normalise  # noqa: E402

#: Golden-ratio steps around the hue circle keep neighbouring law indices far apart in colour.
_HUE_STEP = 0.6180339887498949


def law_colours(n_laws: int) -> np.ndarray:
    """(n_laws, 3) RGB colours, distinct for many laws: hues spread by the golden ratio, and two
    alternating saturation/value levels so that laws with nearby hues still differ."""
    colours = np.empty((n_laws, 3))
    for j in range(n_laws):
        hue = (j * _HUE_STEP) % 1.0
        saturation, value = ((0.55, 0.95), (0.85, 0.75))[j % 2]
        colours[j] = colorsys.hsv_to_rgb(hue, saturation, value)
    return colours


def _slice_polygon(A2: np.ndarray, b2: np.ndarray, centre: np.ndarray, half: np.ndarray) -> np.ndarray | None:
    """Vertices, in order around the boundary, of {x : A2 x ≤ b2} ⊂ R², or None without interior.

    The test for an interior is made in the slice scaled to [-1, 1]², where RADIUS_TOL applies.
    """
    As, bs, consistent = normalise(A2 * half, b2 - A2 @ centre)
    if not consistent:
        return None
    if As.shape[0] == 0:
        raise ValueError("a region is unbounded in the plotted slice")
    interior, radius = chebyshev(As, bs)
    if interior is None or radius <= RADIUS_TOL:
        return None
    points = HalfspaceIntersection(np.hstack([As, -bs[:, None]]), interior).intersections
    mean = points.mean(axis=0)
    points = points[np.argsort(np.arctan2(points[:, 1] - mean[1], points[:, 0] - mean[0]))]
    # Vertices met by several halfspaces come out several times; one copy each keeps the fan clean.
    gap = np.linalg.norm(points - np.roll(points, 1, axis=0), axis=1)
    points = points[gap > RADIUS_TOL]
    return centre + half * points


def _slice_point(ntheta: int, dims: tuple[int, int], fixed: np.ndarray) -> np.ndarray:
    point = np.zeros(ntheta)
    others = [i for i in range(ntheta) if i not in dims]
    point[others] = fixed
    return point


def plot_partition(
    path: str | pathlib.Path,
    regions_A: Sequence[np.ndarray],
    regions_b: Sequence[np.ndarray],
    law_of_region: np.ndarray,
    laws_K: np.ndarray,
    laws_k: np.ndarray,
    *,
    dims: tuple[int, int] = (0, 1),
    fixed: Sequence[float] | None = None,
    output: int = 0,
    labels: Sequence[str] | None = None,
    output_label: str | None = None,
    title: str | None = None,
    dpi: int = 120,
) -> pathlib.Path:
    """Draw the regions over the slice θ_others = fixed and the applied output u_output over it.

    Parameters
    ----------
    path:
        The PNG to write (parent folders are created).
    regions_A, regions_b:
        The bounded regions {θ : A_r θ ≤ b_r}, θ in original units.
    law_of_region, laws_K, laws_k:
        Law index of each region; laws u = K_j θ + k_j, shape (n_laws, n_out, nθ) and (n_laws, n_out).
    dims:
        The two coordinates of θ on the axes.
    fixed:
        The values of the other coordinates, either nθ − 2 of them in increasing index order or a full
        θ whose entries at ``dims`` are ignored. By default the mean of the regions' vertices, which
        lies in the feasible set, so that the slice is never empty.
    output:
        Which entry of u the second panel shows.
    labels, output_label, title:
        Axis names of θ (one per coordinate), the name of u_output, and a title over both panels.

    Returns the path of the PNG.
    """
    laws_K = np.asarray(laws_K, dtype=float)
    laws_k = np.asarray(laws_k, dtype=float)
    law_of_region = np.asarray(law_of_region, dtype=int).reshape(-1)
    As = [np.atleast_2d(np.asarray(A, dtype=float)) for A in regions_A]
    bs = [np.asarray(b, dtype=float).reshape(-1) for b in regions_b]
    ntheta = As[0].shape[1]
    dims = (int(dims[0]), int(dims[1]))
    if ntheta < 2 or dims[0] == dims[1] or not all(0 <= d < ntheta for d in dims):
        raise ValueError(f"dims must be two different coordinates of θ ∈ R^{ntheta}, got {dims}")
    if not 0 <= output < laws_K.shape[1]:
        raise ValueError(f"output must lie in [0, {laws_K.shape[1]}), got {output}")
    others = [i for i in range(ntheta) if i not in dims]

    vertices = []
    for r, (A, b) in enumerate(zip(As, bs, strict=True)):
        An, bn, _ = normalise(A, b)
        interior, radius = chebyshev(An, bn)
        if interior is None or radius <= 0:
            raise ValueError(f"region {r} has an empty interior")
        vertices.append(HalfspaceIntersection(np.hstack([An, -bn[:, None]]), interior).intersections)
    stacked = np.vstack(vertices)
    if fixed is None:
        fixed_others = stacked.mean(axis=0)[others]
    else:
        fixed = np.asarray(fixed, dtype=float).reshape(-1)
        if fixed.size == ntheta:
            fixed_others = fixed[others]
        elif fixed.size == len(others):
            fixed_others = fixed
        else:
            raise ValueError(f"fixed must have {len(others)} or {ntheta} entries, got {fixed.size}")
    base = _slice_point(ntheta, dims, fixed_others)
    lo, hi = stacked[:, list(dims)].min(axis=0), stacked[:, list(dims)].max(axis=0)
    centre, half = 0.5 * (lo + hi), np.where(hi > lo, 0.5 * (hi - lo), 1.0)

    colours = law_colours(laws_K.shape[0])
    polygons, faces, laws_shown = [], [], set()
    points, triangles, values = [], [], []
    for A, b, law in zip(As, bs, law_of_region, strict=True):
        polygon = _slice_polygon(A[:, list(dims)], b - A[:, others] @ fixed_others, centre, half)
        if polygon is None or polygon.shape[0] < 3:
            continue
        polygons.append(polygon)
        faces.append(colours[law])
        laws_shown.add(int(law))
        # u is affine on the region, so Gouraud shading of a fan of its polygon is exact.
        full = np.repeat(base[None, :], polygon.shape[0], axis=0)
        full[:, list(dims)] = polygon
        first = sum(len(p) for p in points)
        points.append(polygon)
        values.append(full @ laws_K[law, output] + laws_k[law, output])
        triangles.extend((first, first + i, first + i + 1) for i in range(1, polygon.shape[0] - 1))
    if not polygons:
        raise ValueError("the slice does not meet the interior of any region")

    names = list(labels) if labels is not None else [f"θ_{i}" for i in range(ntheta)]
    fig, (ax_part, ax_out) = plt.subplots(1, 2, figsize=(13, 5.5), constrained_layout=True)
    ax_part.add_collection(PolyCollection(polygons, facecolors=faces, edgecolors="k", linewidths=0.3))
    ax_part.set_title(f"{len(polygons)} regions, {len(laws_shown)} laws in the slice")

    xy = np.vstack(points)
    mesh = Triangulation(xy[:, 0], xy[:, 1], np.array(triangles))
    shading = ax_out.tripcolor(mesh, np.concatenate(values), shading="gouraud", cmap="viridis")
    ax_out.add_collection(PolyCollection(polygons, facecolors="none", edgecolors="k", linewidths=0.2))
    label = output_label or f"u_{output}"
    fig.colorbar(shading, ax=ax_out, label=label)
    ax_out.set_title(f"applied {label}")
    for ax in (ax_part, ax_out):
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_xlabel(names[dims[0]])
        ax.set_ylabel(names[dims[1]])
    if others:
        fixed_text = ", ".join(f"{names[i]} = {v:.4g}" for i, v in zip(others, fixed_others, strict=True))
        fig.suptitle((title + ": " if title else "") + fixed_text)
    elif title:
        fig.suptitle(title)

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
