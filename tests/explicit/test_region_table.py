"""The stacked table of critical regions that a solve returns: indexing, round trips, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from services.explicit import MPQP, CriticalRegion, ExplicitLaw, solve
from services.explicit.region import RegionTable


def projection_law():
    """z* = projection of θ ∈ [−2, 2]² onto [−1, 1]²: nine regions with 0, 1 or 2 active constraints."""
    eye = np.eye(2)
    problem = MPQP(2 * eye, np.zeros(2), -2 * eye, np.vstack([eye, -eye]), np.ones(4), np.zeros((4, 2)),
                   [-2.0, -2.0], [2.0, 2.0])
    return solve(problem)


def assert_same_region(a: CriticalRegion, b: CriticalRegion) -> None:
    for field in dataclasses.fields(CriticalRegion):
        np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name), err_msg=field.name)


def test_each_region_holds_its_own_rows_and_multipliers() -> None:
    table = projection_law().regions
    assert isinstance(table, RegionTable) and len(table) == 9
    assert sorted(len(r.active_set) for r in table) == [0, 1, 1, 1, 1, 2, 2, 2, 2]
    for region in table:
        # The centre lies strictly inside its own region, and z* there is the projection.
        assert np.all(region.A_r @ region.center < region.b_r)
        np.testing.assert_allclose(region.optimiser(region.center), np.clip(region.center, -1, 1), atol=1e-12)
        assert region.L.shape == (len(region.active_set), 2) and region.l.shape == (len(region.active_set),)
        # Inside a region, each active constraint's multiplier is strictly positive.
        assert np.all(region.L @ region.center + region.l > 0)


def test_rebuilding_the_table_from_its_regions_gives_the_same_regions() -> None:
    table = projection_law().regions
    copy = RegionTable.of(list(table), ntheta=2)
    assert len(copy) == len(table)
    for a, b in zip(table, copy, strict=True):
        assert_same_region(a, b)
    np.testing.assert_array_equal(copy.row_ends, table.row_ends)


def test_indexing_slicing_and_row_blocks() -> None:
    table = projection_law().regions
    assert_same_region(table[-1], table[len(table) - 1])
    picked = table[1::3]
    assert len(picked) == 3
    for region, i in zip(picked, range(1, 9, 3), strict=True):
        assert_same_region(region, table[i])
    blocks_A, blocks_b = table.row_blocks()
    for region, A, b in zip(table, blocks_A, blocks_b, strict=True):
        np.testing.assert_array_equal(A, region.A_r)
        np.testing.assert_array_equal(b, region.b_r)
    with pytest.raises(IndexError, match="region 9 of 9"):
        table[9]
    with pytest.raises(IndexError):
        table[-10]


def test_the_law_file_keeps_every_region() -> None:
    law = projection_law()
    loaded = ExplicitLaw.from_dict(law.to_dict())
    for a, b in zip(law.regions, loaded.regions, strict=True):
        assert_same_region(a, b)


def test_an_empty_table() -> None:
    table = RegionTable.of([], ntheta=3)
    assert len(table) == 0 and list(table) == [] and table.row_blocks() == ([], [])
    with pytest.raises(IndexError):
        table[0]


def test_arrays_of_different_region_counts_are_rejected() -> None:
    table = projection_law().regions
    with pytest.raises(ValueError, match="regions per array differ: {'K': 8}"):
        RegionTable(table.A_r, table.b_r, table.row_ends, table.active_sets, table.K[:-1], table.k, table.L,
                    table.l, table.Q_v, table.q_v, table.c_v, table.centres, table.radii)
