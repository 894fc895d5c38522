"""Paper A's Table 5, step test and load test (``empc bench pmsm``), as a benchmark of this package.

    .venv/bin/python -m tests.benchmarks.bench_table5            # the full bench (writes out/bench/table5.md)
    .venv/bin/python -m tests.benchmarks.bench_table5 --quick    # 1 controller × 1 speed × 1 s
"""

from __future__ import annotations

import argparse

from services.reports.bench import DEFAULT_WORKERS, run_bench


def main(quick: bool = False) -> dict:
    """Run the bench, print its tables and return the metrics of every run, keyed "test/controller/rpm"."""
    outcome = run_bench(quick=quick, workers=DEFAULT_WORKERS)
    runs = {f"{test}/{controller}/{rpm:g}": m for (test, controller, rpm), m in outcome["results"].items()}
    return {"runs": runs, "failures": outcome["failures"], "wall_s": outcome["wall_s"],
            "files": [str(p) for p in outcome["files"]]}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one short run instead of the full bench")
    main(quick=parser.parse_args().quick)
