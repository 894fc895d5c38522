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


def test_rank_puts_trf_within_tolerance_first_then_most_ripple() -> None:
    good = {"TRF": TARGETS["TRF"] * (1 + 0.5 * TOLERANCE)}
    bad = {"TRF": TARGETS["TRF"] * (1 + 2 * TOLERANCE)}
    most = (PLAUSIBLE_MAX["flux"], PLAUSIBLE_MAX["cogging"], PLAUSIBLE_MAX["sensors"])
    less = (PLAUSIBLE_MAX["flux"], 0.0, PLAUSIBLE_MAX["sensors"])
    ordered = sorted([(most, bad), (less, good), (most, good)], key=lambda fr: rank(*fr))
    assert ordered == [(most, good), (less, good), (most, bad)]


@pytest.mark.slow
def test_frozen_defaults_keep_the_calibrated_trf() -> None:
    from services.plants import RippleConfig
    from services.plants.calibration import evaluate, miss

    result = evaluate(RippleConfig())
    assert miss(result, "TRF") <= TOLERANCE
