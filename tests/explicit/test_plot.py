"""The partition plot: a PNG whose left panel shows every law of the slice in its own colour."""

from __future__ import annotations

import matplotlib.image
import numpy as np
import pytest

from services.explicit.plot import law_colours, plot_partition
from tests.explicit.test_tree import Partition, box_grid, saturated_1d, voronoi


def draw(partition: Partition, path, **options):
    return plot_partition(path, partition.region_A, partition.region_b, partition.law_of_region,
                          partition.laws_K, partition.laws_k, **options)


def pixels(path) -> np.ndarray:
    image = matplotlib.image.imread(path)
    return np.round(image[..., :3] * 255).astype(int)


def colour_set(image: np.ndarray) -> set[tuple[int, int, int]]:
    return set(map(tuple, image.reshape(-1, 3).tolist()))


def test_every_law_of_the_slice_shows_in_its_colour(tmp_path) -> None:
    partition = voronoi(30, 2, seed=31)
    path = draw(partition, tmp_path / "sub" / "partition.png", title="Voronoi")
    assert path.exists() and path.stat().st_size > 10_000
    image = pixels(path)
    left = colour_set(image[:, : image.shape[1] // 2])
    expected = {tuple(np.round(c * 255).astype(int).tolist()) for c in law_colours(partition.n_laws)}
    assert expected <= left
    # The output panel is a smooth colour map: hundreds of distinct shades.
    assert len(colour_set(image[:, image.shape[1] // 2:])) > 500


def test_slice_of_a_higher_dimensional_partition(tmp_path) -> None:
    partition = voronoi(40, 3, seed=32, n_laws=10)
    centre = 0.5 * (partition.lo + partition.hi)
    by_others = draw(partition, tmp_path / "a.png", dims=(2, 0), fixed=[centre[1]], output=1)
    by_full = draw(partition, tmp_path / "b.png", dims=(2, 0), fixed=centre, output=1)
    assert by_others.read_bytes() == by_full.read_bytes()
    left = colour_set(pixels(by_others)[:, : pixels(by_others).shape[1] // 2])
    shown = {tuple(np.round(c * 255).astype(int).tolist()) for c in law_colours(partition.n_laws)} & left
    assert len(shown) >= 5


def test_default_slice_meets_the_partition(tmp_path) -> None:
    assert draw(box_grid((3, 4, 2), 6, seed=33), tmp_path / "grid.png").exists()


def test_bad_requests_are_refused(tmp_path) -> None:
    partition = voronoi(10, 3, seed=34)
    with pytest.raises(ValueError, match="dims"):
        draw(partition, tmp_path / "x.png", dims=(1, 1))
    with pytest.raises(ValueError, match="output"):
        draw(partition, tmp_path / "x.png", output=5)
    with pytest.raises(ValueError, match="does not meet"):
        draw(partition, tmp_path / "x.png", fixed=[partition.hi[2] + 1.0])
    with pytest.raises(ValueError, match="dims"):
        draw(saturated_1d(), tmp_path / "x.png")
