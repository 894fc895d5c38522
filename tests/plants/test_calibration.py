"""The calibration's mapping from factors to ripple causes, and its ranking rule."""

from __future__ import annotations

import pytest

from services.plants.calibration import (
    FLUX_SHAPE,
    PLAUSIBLE_MAX,
    TARGETS,
    TOLERANCE,
    rank,
    ripple_from_factors,
)


def test_flux_factor_sets_the_back_emf_harmonics_in_their_ratios() -> None:
    r = ripple_from_factors(0.05, 0.0, 0.0)
    emf = {5: 5 * r.psi_5, 7: 7 * r.psi_7, 11: 11 * r.psi_11, 13: 13 * r.psi_13}
    for n, ratio in FLUX_SHAPE.items():
        assert emf[n] == pytest.approx(0.05 * ratio)
    assert r.T_cog_6 == 0.0 and r.offset_a == 0.0 and r.gain_a == 0.0


def test_zero_factors_are_the_ideal_drive() -> None:
    r = ripple_from_factors(0.0, 0.0, 0.0)
    assert all(v == 0.0 for v in vars(r).values())


def test_rank_puts_trf_and_thd_within_tolerance_first_then_the_closest_then_most_ripple() -> None:
    def result(trf_miss: float, thd_miss: float) -> dict:
        return {"TRF": TARGETS["TRF"] * (1 + trf_miss), "THD": TARGETS["THD"] * (1 + thd_miss)}

    close, near, off = result(0.01, 0.02), result(0.1, 0.1), result(0.01, 2 * TOLERANCE)
    most = (PLAUSIBLE_MAX["flux"], PLAUSIBLE_MAX["cogging"], PLAUSIBLE_MAX["sensors"])
    less = (PLAUSIBLE_MAX["flux"], 0.0, PLAUSIBLE_MAX["sensors"])
    ordered = sorted([(most, off), (less, near), (most, close), (less, close)], key=lambda fr: rank(*fr))
    assert ordered == [(most, close), (less, close), (less, near), (most, off)]


@pytest.mark.slow
def test_frozen_defaults_keep_the_calibrated_trf_and_thd() -> None:
    from services.plants import RippleConfig
    from services.plants.calibration import evaluate, miss

    result = evaluate(RippleConfig())
    assert miss(result, "TRF") <= TOLERANCE
    assert miss(result, "THD") <= TOLERANCE
