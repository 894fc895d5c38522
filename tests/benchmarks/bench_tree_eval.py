"""Point location and evaluation of paper A's EMPSC law: Python single point and batch, compiled C.

    .venv/bin/python -m tests.benchmarks.bench_tree_eval [--horizon 8] [--points 20000] [--quick]

The law is ``solve(build_empsc_problem(N_p), outputs=APPLIED_OUTPUTS)``. Evaluation points are σ
uniform in the parameter box, kept where the law is defined (σ ∈ F). Rows:

* ``python locate`` — ``law.tree.locate(σ)``, σ a list of floats: the tree descent alone;
* ``python law(σ)`` — ``law(σ)`` from an ndarray to an ndarray, feasible-set test included;
* ``python law.point(σ)`` — the same generated evaluator, from an ndarray to a tuple of floats;
* ``python batch`` — ``law.evaluate`` on the whole batch (and ``tree.locate_batch`` alone);
* ``C double`` / ``C float`` — the exported evaluator compiled with ``gcc -O2``, timed over the points
  in memory, and its instructions per call counted by ``valgrind --tool=callgrind``.

The comparison with online QP solvers (daqp, piqp) is ``bench_online_eval``.

Times are CPU time of the process (Python's process_time, C's CLOCK_PROCESS_CPUTIME_ID) per point, the
best of ``REPEATS`` runs, so that other load on the machine does not count; run it with
OMP_NUM_THREADS=1 so that numpy's batch work stays on one thread. Writes
``out/bench/tree_eval.{csv,md}``.
Targets (issue 2 §5): batch ≥ 1e6 points/s, C < 100 ns per point.
"""

from __future__ import annotations

import argparse
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from tests.benchmarks import OUT_DIR, write_table

FULL_HORIZON = 8
QUICK_HORIZON = 2
FULL_POINTS = 20_000
QUICK_POINTS = 500
FULL_BATCH = 1_000_000
QUICK_BATCH = 10_000
#: Points evaluated under callgrind (it runs ~50× slower than native).
CALLGRIND_POINTS = 2_000
REPEATS = 5
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Werror"]
#: Seconds any compiler, driver or valgrind run may take.
RUN_TIMEOUT = 600
COLUMNS = ("evaluator", "ns_per_point", "points_per_s", "instructions", "note")

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "NAME.h"

/* argv[1]: number of points on stdin (nθ numbers each); argv[2]: repetitions over all of them.
 * Prints the best nanoseconds per evaluation and a checksum that keeps the calls alive. */
int main(int argc, char **argv)
{
    long n = atol(argv[1]), reps = atol(argv[2]), i, r;
    NAME_float *theta = malloc(sizeof(NAME_float) * NAME_N_THETA * (size_t) n);
    NAME_float out[NAME_N_OUT];
    double x, best = 1e300, sum = 0.0;
    struct timespec t0, t1;
    int j, failed = 0;
    for (i = 0; i < n * NAME_N_THETA; ++i) {
        if (scanf("%lf", &x) != 1) {
            return 2;
        }
        theta[i] = (NAME_float) x;
    }
    for (r = 0; r < reps; ++r) {
        clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t0);
        for (i = 0; i < n; ++i) {
            failed += NAME_evaluate(theta + i * NAME_N_THETA, out);
            sum += out[0];
        }
        clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t1);
        x = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / (double) n;
        if (x < best) {
            best = x;
        }
    }
    for (j = 0; j < NAME_N_OUT; ++j) {
        sum += out[j];
    }
    printf("%.3f %d %.17g\n", best, failed, sum);
    free(theta);
    return 0;
}
"""


def _best_per_point(run, count: int) -> float:
    """Best of REPEATS runs of ``run()`` in CPU seconds of this process, per point."""
    best = np.inf
    for _ in range(REPEATS):
        started = time.process_time()
        run()
        best = min(best, time.process_time() - started)
    return best / count


def _time_loop(function, items: list) -> float:
    def run() -> None:
        for item in items:
            function(item)

    return _best_per_point(run, len(items))


def _compile(folder: pathlib.Path, law, float_type: str) -> pathlib.Path:
    name = f"empsc_{float_type}"
    _, c_path = law.export_c(folder, name=name, float_type=float_type)
    driver = folder / f"{name}_driver.c"
    driver.write_text(DRIVER.replace("NAME_N_", name.upper() + "_N_").replace("NAME", name))
    binary = folder / f"{name}_driver"
    subprocess.run(["gcc", *CFLAGS, "-I", str(folder), str(c_path), str(driver), "-o", str(binary)],
                   check=True, capture_output=True, text=True, timeout=RUN_TIMEOUT)
    return binary


def _points_text(points: np.ndarray) -> str:
    return "\n".join(" ".join(repr(float(x)) for x in row) for row in points) + "\n"


def _c_timing(binary: pathlib.Path, points: np.ndarray) -> tuple[float, int]:
    """Best ns per call over the points, and how many calls reported θ outside the partition."""
    result = subprocess.run([str(binary), str(len(points)), str(REPEATS)], input=_points_text(points),
                            check=True, capture_output=True, text=True, timeout=RUN_TIMEOUT)
    ns, failed, _ = result.stdout.split()
    return float(ns), int(failed)


def _callgrind_instructions(binary: pathlib.Path, points: np.ndarray, function: str) -> float | None:
    """Instructions per call of ``function``, inclusive, counted by callgrind; None without valgrind."""
    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        return None
    out_file = binary.parent / f"{binary.name}.callgrind"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out_file}",
                    f"--toggle-collect={function}", str(binary), str(len(points)), "1"],
                   input=_points_text(points), check=True, capture_output=True, text=True,
                   timeout=RUN_TIMEOUT)
    report = subprocess.run(["callgrind_annotate", "--inclusive=yes", str(out_file)], check=True,
                            capture_output=True, text=True, timeout=RUN_TIMEOUT).stdout
    # With collection toggled on inside the function only, the total is the function's inclusive count.
    match = re.search(r"^\s*([\d,]+)\s.*PROGRAM TOTALS", report, re.MULTILINE)
    if match is None:
        return None
    return int(match.group(1).replace(",", "")) / len(points)


def main(quick: bool = False, *, horizon: int | None = None, n_points: int | None = None) -> dict:
    """Run the benchmark; ``quick``: N_p = 2, 500 points, a 1e4-point batch, output in out/bench/quick."""
    from services.control.empsc import APPLIED_OUTPUTS, build_empsc_problem
    from services.explicit import solve

    horizon = horizon or (QUICK_HORIZON if quick else FULL_HORIZON)
    n_points = n_points or (QUICK_POINTS if quick else FULL_POINTS)
    n_batch = QUICK_BATCH if quick else FULL_BATCH
    out_dir = OUT_DIR / "quick" if quick else OUT_DIR
    problem = build_empsc_problem(N_p=horizon)
    law = solve(problem, outputs=list(APPLIED_OUTPUTS))
    tree = law.tree

    rng = np.random.default_rng(0)
    candidates = rng.uniform(problem.theta_min, problem.theta_max, (4 * n_batch, problem.ntheta))
    inside = candidates[~np.isnan(law.evaluate(candidates)[:, 0])]
    if inside.shape[0] < n_points:
        raise RuntimeError(f"only {inside.shape[0]} of {candidates.shape[0]} box samples lie in F")
    points = inside[:n_points]
    batch = np.resize(inside, (n_batch, problem.ntheta))

    rows: list[dict] = []

    def row(name: str, seconds: float, note: str = "", instructions: float | None = None) -> None:
        rows.append({
            "evaluator": name,
            "ns_per_point": round(seconds * 1e9, 1),
            "points_per_s": f"{1.0 / seconds:.3g}",
            "instructions": None if instructions is None else round(instructions, 1),
            "note": note,
        })

    as_lists = points.tolist()
    row("python locate", _time_loop(tree.locate, as_lists), "tree descent, σ as list")
    row("python law(σ)", _time_loop(law, list(points)), "ndarray in and out, F test included")
    row("python law.point(σ)", _time_loop(law.point, list(points)), "ndarray in, tuple out, F test included")
    row("python batch locate", _best_per_point(lambda: tree.locate_batch(batch), n_batch),
        f"{n_batch} points")
    row("python batch law", _best_per_point(lambda: law.evaluate(batch), n_batch),
        f"{n_batch} points, F test included")
    if shutil.which("gcc") is not None:
        with tempfile.TemporaryDirectory() as folder:
            for float_type in ("double", "float"):
                binary = _compile(pathlib.Path(folder), law, float_type)
                ns, failed = _c_timing(binary, batch[: max(n_points, 100_000)])
                count = _callgrind_instructions(binary, points[:CALLGRIND_POINTS],
                                                f"empsc_{float_type}_evaluate")
                row(f"C {float_type}", ns * 1e-9, f"gcc -O2; {failed} calls said outside", count)

    notes = [
        f"EMPSC N_p = {horizon}: {law.n_regions} regions, {law.n_laws} laws, tree depth {tree.depth}, "
        f"{tree.n_nodes} nodes, {tree.nbytes} bytes; tree built in {law.tree_seconds:.2f} s, "
        f"partition solved in {law.seconds:.2f} s",
        f"{len(points)} single points in F, best of {REPEATS} runs",
    ]
    write_table("tree_eval", COLUMNS, rows, notes, out_dir=out_dir)
    return {"horizon": horizon, "rows": rows, "depth": tree.depth, "n_laws": law.n_laws,
            "n_regions": law.n_regions, "tree_nodes": tree.n_nodes, "tree_seconds": law.tree_seconds}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--horizon", type=int, default=None, help=f"N_p (default {FULL_HORIZON})")
    parser.add_argument("--points", type=int, default=None, help=f"single points (default {FULL_POINTS})")
    parser.add_argument("--quick", action="store_true", help="N_p = 2 and few points: a smoke run")
    args = parser.parse_args()
    main(args.quick, horizon=args.horizon, n_points=args.points)
    sys.exit(0)
