"""Calibration of the drive emulator against the PI column of paper A, Table 5, at 2000 rpm (issue 3).

Run once, then freeze the result as the defaults of :class:`RippleConfig` and :class:`DriveConfig`:

    .venv/bin/python -m services.plants.calibration            # the grid search, 2 worker processes

The PI baseline (services.control.pi, 125 Hz pole-zero cancellation) runs a step to 2000 rpm; the
metrics (services.control.metrics) are taken over the steady window [STEADY_FROM, DURATION):

- SR on the measured (FOAW) speed, beside the true-speed ripple;
- TRF on the generated torque τ_m at every current-loop step;
- THD on the true phase-a current, harmonics 2…40.

Causes are scaled by three factors on fixed shapes (per unit of the factor):

- flux: the back-EMF harmonics e_n = n ψ_n in the ratios e_5 : e_7 : e_11 : e_13 = 1 : 0.6 : 0.25 : 0.15;
- cogging: T_cog_6 : T_cog_12 = 1 : 0.4 (Nm);
- sensors: offset_a, offset_b = 1, −0.6 (A) and gain_a, gain_b = +1 %, −1 % per 0.02 A of offset.

Plausibility caps bound each factor (PLAUSIBLE_MAX): back-EMF harmonics of a few percent, cogging of a
few percent of rated torque, offsets below 1 % of a ±10 A sensor range. Inside the caps the search
puts TRF and THD within tolerance (:func:`rank`); SR is reported, not fitted, because no cause inside
the caps reaches it.

Result (run of 16 Dec 2026, 100 grid points × 2 seeds, about 10 min on 2 loaded cores, with the
drive's F = 6e-5 Nm·s/rad), frozen as the defaults of RippleConfig, with the FOAW window of
DriveConfig at 80 samples:

=============================  =========  ==========  ============  ==================
PI at 2000 rpm                 SR (rpm)   true SR     TRF (%)       THD (%)
=============================  =========  ==========  ============  ==================
paper A, Table 5               21         –           37.5          21.1
ideal drive (no ripple)        0.71       0.54        19.7          0.53
chosen (flux 4 %, cog 1.25     1.06       0.71        37.3 (−1 %)   22.2 (+5 %)
mNm, offsets 60/−36 mA,
gain ±3 %)
=============================  =========  ==========  ============  ==================

The first calibration (14 Dec) ran before the drive's friction was corrected from Table 2's 6e-4 to
6e-5 Nm·s/rad; with 6e-4 the unloaded phase current was ten times larger, which had kept THD at
3.4 %. It was re-run once for the corrected drive, and is frozen again.

Why SR cannot be met:

- The PI's K_p = ω_c J / K_t = 4.3 A per rad/s turns any measured-speed ripple above a few Hz into
  i_q ripple, and so into torque ripple. The SR probe measures it: sensor offsets of 0.25, 0.5 and
  1 A, 3 to 12 times the plausible cap, give SR 2.0, 3.5 and 18 rpm at TRF 76, 156 and 608 %.
  21 rpm of measured ripple is out of reach of any drive whose TRF is near 37.5 %.

This module depends on services.control (controller, metrics, runner), which itself depends on the
plants; it is therefore not imported by :mod:`services.plants`.
"""

from __future__ import annotations

import argparse
import itertools
from concurrent.futures import ProcessPoolExecutor

from services.control import metrics
from services.control.pi import PISpeedController
from services.control.simulation import run_scenario

from ._drive import PMSMDrive
from ._params import DriveConfig, PMSMParams, RippleConfig

#: Paper A, Table 5, PI column at 2000 rpm: SR (rpm), TRF (%), THD (%).
TARGETS = {"SR": 21.0, "TRF": 37.5, "THD": 21.1}
#: Accepted relative miss on each target.
TOLERANCE = 0.15
SPEED_RPM = 2000.0
#: Simulated time (s) and start of the steady window (s); the PI settles in about 0.35 s.
DURATION = 3.0
STEADY_FROM = 1.0
#: Back-EMF harmonic ratios e_5 : e_7 : e_11 : e_13 of the flux shape (e_n = n ψ_n).
FLUX_SHAPE = {5: 1.0, 7: 0.6, 11: 0.25, 13: 0.15}
#: T_cog_12 per unit of T_cog_6.
COGGING_12_RATIO = 0.4
#: offset_b per unit of offset_a, and relative gain error per ampere of offset_a.
OFFSET_B_RATIO = -0.6
GAIN_PER_OFFSET = 0.5
#: Largest plausible factor of each cause: e_5 (p.u. of the fundamental), T_cog_6 (Nm), offset_a (A).
PLAUSIBLE_MAX = {"flux": 0.06, "cogging": 0.005, "sensors": 0.08}
#: Grid points of the cogging and sensor factors, and of the flux factor, each from 0 to its cap.
GRID_POINTS = 5
FLUX_GRID_POINTS = 4
#: Noise seeds each grid point is run with; the metrics are averaged (TRF, a pk-pk, varies by a few %).
SEEDS = (0, 1)
#: Sensor offsets (A) of the SR probe, 3 to 12 times the plausible cap.
SR_PROBE_OFFSETS = (0.25, 0.5, 1.0)


def ripple_from_factors(flux: float, cogging: float, sensors: float) -> RippleConfig:
    """The ripple causes at the given factors (e_5 in p.u., T_cog_6 in Nm, offset_a in A)."""
    return RippleConfig(
        T_cog_6=cogging,
        T_cog_12=COGGING_12_RATIO * cogging,
        psi_5=flux * FLUX_SHAPE[5] / 5,
        psi_7=flux * FLUX_SHAPE[7] / 7,
        psi_11=flux * FLUX_SHAPE[11] / 11,
        psi_13=flux * FLUX_SHAPE[13] / 13,
        offset_a=sensors,
        offset_b=OFFSET_B_RATIO * sensors,
        gain_a=GAIN_PER_OFFSET * sensors,
        gain_b=-GAIN_PER_OFFSET * sensors,
    )


def evaluate(ripple: RippleConfig, config: DriveConfig | None = None, seed: int = 0) -> dict[str, float]:
    """SR (measured and true, rpm), TRF (%) and THD (%) of the PI baseline at SPEED_RPM."""
    drive = PMSMDrive(ripple=ripple, config=config, seed=seed)
    out = run_scenario(PISpeedController(), drive, SPEED_RPM, DURATION)
    meas = metrics.steady_window(out.t, STEADY_FROM)
    true = metrics.steady_window(out.truth_t, STEADY_FROM)
    f_e = SPEED_RPM / 60.0 * PMSMParams().p
    return {
        "SR": metrics.speed_ripple(out.omega_m[meas]),
        "SR_true": metrics.speed_ripple(out.truth_omega_m[true]),
        "TRF": metrics.torque_ripple_factor(out.truth_tau_m[true]),
        "THD": metrics.current_thd(out.truth_t[true], out.truth_i_abc[true, 0], f_e),
    }


def miss(result: dict[str, float], key: str) -> float:
    """Relative miss |x/target − 1| of one metric."""
    return abs(result[key] / TARGETS[key] - 1.0)


def rank(factors: tuple[float, float, float], result: dict[str, float]) -> tuple[bool, float, float, float]:
    """Sort key, best first: TRF and THD both within tolerance, then the smaller sum of their misses,
    then the most flux and the most of the other causes (the most physical ripple for the PDOB).

    SR does not move with any plausible cause (see the module docstring), so it is not fitted.
    """
    flux, cogging, sensors = factors
    others = cogging / PLAUSIBLE_MAX["cogging"] + sensors / PLAUSIBLE_MAX["sensors"]
    trf, thd = miss(result, "TRF"), miss(result, "THD")
    return (max(trf, thd) > TOLERANCE, trf + thd, -flux, -others)


def _evaluate_factors(factors: tuple[float, float, float]) -> tuple[tuple[float, float, float], dict]:
    runs = [evaluate(ripple_from_factors(*factors), seed=seed) for seed in SEEDS]
    return factors, {k: sum(r[k] for r in runs) / len(runs) for k in runs[0]}


def calibrate(
    workers: int = 2, grid_points: int = GRID_POINTS
) -> list[tuple[tuple[float, float, float], dict]]:
    """Evaluate the factor grid (metrics averaged over SEEDS); return (factors, result) pairs, best first."""
    axes = [
        [PLAUSIBLE_MAX[name] * i / (grid_points - 1) for i in range(grid_points)]
        for name in ("flux", "cogging", "sensors")
    ]
    axes[0] = [PLAUSIBLE_MAX["flux"] * i / (FLUX_GRID_POINTS - 1) for i in range(FLUX_GRID_POINTS)]
    grid = list(itertools.product(*axes))
    with ProcessPoolExecutor(workers) as pool:
        results = list(pool.map(_evaluate_factors, grid))
    return sorted(results, key=lambda fr: rank(*fr))


def _row(factors: tuple[float, float, float], result: dict[str, float]) -> str:
    return (
        f"flux e5 {factors[0]:.3f}  cog {factors[1] * 1e3:.2f} mNm  offset {factors[2]:.3f} A  |  "
        f"SR {result['SR']:5.2f} rpm (true {result['SR_true']:4.2f})  TRF {result['TRF']:5.1f} %  "
        f"THD {result['THD']:5.2f} %"
    )


def main() -> None:
    """The ideal-drive floor, the SR probe, the grid ranked best first, and the chosen ripple."""
    parser = argparse.ArgumentParser(description="Calibrate the PMSM ripple amplitudes (issue 3).")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--grid", type=int, default=GRID_POINTS, help="points of the cogging and sensor axes")
    args = parser.parse_args()
    print("targets:", TARGETS, f"± {TOLERANCE:.0%}")
    print("ideal drive (measurement chain only):", _row((0.0, 0.0, 0.0), evaluate(RippleConfig.none())))
    print("SR probe: sensor errors far beyond plausible, to see what SR costs in TRF")
    for offset in SR_PROBE_OFFSETS:
        print("  ", _row((0.0, 0.0, offset), evaluate(ripple_from_factors(0.0, 0.0, offset))))
    ranked = calibrate(args.workers, args.grid)
    print("grid, best first:")
    for factors, result in ranked:
        print("  ", _row(factors, result))
    best_factors, best = ranked[0]
    print("chosen:", ripple_from_factors(*best_factors))
    print("within tolerance:", {k: miss(best, k) <= TOLERANCE for k in TARGETS})


if __name__ == "__main__":
    main()
