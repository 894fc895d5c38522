"""Wall-clock time of a 10 s PMSM scenario (20 000 speed periods, 200 000 current-loop steps).

Target: under 10 s on this machine, PI speed loop included, calibrated ripple on, step to 2000 rpm.

    .venv/bin/python -m tests.benchmarks.bench_pmsm_speed            # the full 10 s scenario
    .venv/bin/python -m tests.benchmarks.bench_pmsm_speed --quick    # 0.2 s smoke run
"""

from __future__ import annotations

import argparse
import time

from services.control.pi import PISpeedController
from services.control.simulation import run_scenario
from services.plants import PMSMDrive

#: Simulated time of the benchmark scenario (s) and the wall-clock budget for it (s).
SCENARIO_S = 10.0
TARGET_S = 10.0
QUICK_S = 0.2
SPEED_RPM = 2000.0


def main(quick: bool = False) -> dict[str, float]:
    """Run the scenario, print the timing and return it (simulated, wall and CPU s, ratio to the target)."""
    simulated = QUICK_S if quick else SCENARIO_S
    drive = PMSMDrive(seed=0)
    start = time.perf_counter()
    cpu_start = time.process_time()
    result = run_scenario(PISpeedController(), drive, SPEED_RPM, simulated)
    wall = time.perf_counter() - start
    # CPU time beside wall time: on a shared, loaded machine the two part ways
    cpu = time.process_time() - cpu_start
    # the target scales with the simulated time, so a quick run reports a comparable ratio
    ratio = wall / (TARGET_S * simulated / SCENARIO_S)
    steps = len(result.truth_t)
    print(
        f"pmsm drive + PI: {simulated:g} s simulated, {len(result.t)} speed periods, {steps} current steps: "
        f"{wall:.2f} s wall ({cpu:.2f} s CPU), {wall / steps * 1e6:.1f} µs per current step, "
        f"{ratio:.2f} × the target ({TARGET_S:g} s per {SCENARIO_S:g} s)"
    )
    return {"simulated_s": simulated, "wall_s": wall, "cpu_s": cpu, "ratio_to_target": ratio}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help=f"simulate {QUICK_S} s instead of {SCENARIO_S} s"
    )
    main(quick=parser.parse_args().quick)
