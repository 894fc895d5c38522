"""Paper A's EMPSC mp-QP for N_p = 2 … 8: ``services.explicit.solve`` against ppopt in one run.

    .venv/bin/python -m tests.benchmarks.bench_empsc [--horizons 2-8] [--limit 60] [--ppopt-limit 600]
                                                     [--points 300] [--only ours|ppopt] [--quick]

The problem is ``services.control.empsc.build_empsc_problem(N_p=…)`` (σ = [d_x, x_d, x, ε, u_c1, u_c2],
z = [u_c, U_0 … U_{N_p−1}]); our law applies ``APPLIED_OUTPUTS`` = [u_c, U_0], so ``laws`` counts the
distinct applied laws and ``regions`` the critical regions of the full optimiser, which is also what
ppopt counts. Each solver runs in its own worker (``tests.benchmarks.TimedWorker``), timed inside it;
ppopt is killed at its limit, and its time is then at least that limit, so the ratio is a lower bound
(marked ``>``). ``seconds`` is our partition (what ppopt computes too); the search tree over it is
built next, timed apart (``tree_seconds``), and checked to locate every point as the partition does.
Our applied outputs are checked against piqp at random σ of the box.

Writes ``out/bench/empsc.{csv,md,json}``. Target (issue 2 §5): N_p = 8 under 1 s, ≥ 50× faster than ppopt.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from tests.benchmarks import (
    OUT_DIR,
    PPOPT_ALGORITHM,
    TimedWorker,
    check_against_piqp,
    ppopt_available,
    problem_to_dict,
    tree_row,
    write_table,
)

FULL_HORIZONS = tuple(range(2, 9))
QUICK_HORIZONS = (2,)
OURS_LIMIT = 60.0
PPOPT_LIMIT = 600.0
QUICK_PPOPT_LIMIT = 60.0
FULL_POINTS = 300
QUICK_POINTS = 30
TARGET_SECONDS = 1.0
TARGET_RATIO = 50.0
TREE_LIMIT = 300.0
COLUMNS = ("N_p", "nz", "m", "regions", "laws", "seconds", "depth", "tree_seconds", "tree_wrong", "max_err",
           "mismatch", "pp_regions", "pp_seconds", "ratio", "same_regions")


def _warmup(name: str, limit: float) -> tuple[str, dict, float]:
    from services.control.empsc import APPLIED_OUTPUTS, build_empsc_problem

    kwargs = {"problem": problem_to_dict(build_empsc_problem(N_p=1)), "points": np.zeros((0, 6))}
    if name == "ours":
        kwargs.update(time_limit=limit, outputs=list(APPLIED_OUTPUTS))
    return name, kwargs, 300.0


def sample_sigma(problem, rng: np.random.Generator, count: int) -> np.ndarray:
    """σ uniform in the box; a quarter of them break u_c1 ≤ u_c2 (outside the parameter set)."""
    return rng.uniform(problem.theta_min, problem.theta_max, size=(count, problem.ntheta))


def main(quick: bool = False, *, horizons: tuple[int, ...] | None = None, limit: float | None = None,
         ppopt_limit: float | None = None, n_points: int | None = None, only: str | None = None,
         algorithm: str = PPOPT_ALGORITHM) -> dict:
    """Run the benchmark; ``quick``: N_p = 2 only, 30 points, ppopt limit 60 s, output in out/bench/quick."""
    from services.control.empsc import APPLIED_OUTPUTS, build_empsc_problem

    which = ("ppopt", "ours") if only is None else (only,)
    if "ppopt" in which and not ppopt_available():
        print("ppopt is not installed (the 'bench' extra): its side is skipped", file=sys.stderr)
        which = tuple(w for w in which if w != "ppopt")
    horizons = horizons or (QUICK_HORIZONS if quick else FULL_HORIZONS)
    limit = limit if limit is not None else OURS_LIMIT
    ppopt_limit = ppopt_limit if ppopt_limit is not None else (QUICK_PPOPT_LIMIT if quick else PPOPT_LIMIT)
    n_points = n_points if n_points is not None else (QUICK_POINTS if quick else FULL_POINTS)
    out_dir = OUT_DIR / "quick" if quick else OUT_DIR
    rng = np.random.default_rng(0)
    outputs = list(APPLIED_OUTPUTS)
    workers = {name: TimedWorker(_warmup(name, limit)) for name in which}
    rows = []
    try:
        for N_p in horizons:
            problem = build_empsc_problem(N_p=N_p)
            data = problem_to_dict(problem)
            points = sample_sigma(problem, rng, n_points)
            row: dict = {"N_p": N_p, "nz": problem.nz, "m": problem.m}
            if "ours" in workers:
                res = workers["ours"].run("ours", 1.5 * limit + 30.0, problem=data, points=points,
                                          time_limit=limit, outputs=outputs)
                if "error" in res:
                    row["error"] = res["error"]
                else:
                    row.update(regions=res["regions"], laws=res["laws"], seconds=res["seconds"])
                    row.update({k: v for k, v in check_against_piqp(problem, points, res["values"], outputs)
                                .items() if k in ("max_err", "mismatch")})
                    row.update(tree_row(workers["ours"], TREE_LIMIT, points, res["values"]))
            if "ppopt" in workers:
                res = workers["ppopt"].run("ppopt", ppopt_limit, problem=data, points=np.zeros((0, 6)),
                                           algorithm=algorithm)
                if "error" in res:
                    row["pp_error"] = res["error"]
                    if res["error"] == "timeout":
                        row["pp_seconds"] = f">{ppopt_limit:g}"
                else:
                    row.update(pp_regions=res["regions"], pp_seconds=res["seconds"])
            if isinstance(row.get("seconds"), float) and row.get("pp_seconds") is not None:
                if isinstance(row["pp_seconds"], float):
                    row["ratio"] = row["pp_seconds"] / row["seconds"]
                else:
                    row["ratio"] = f">{ppopt_limit / row['seconds']:.3g}"
            if row.get("regions") is not None and row.get("pp_regions") is not None:
                row["same_regions"] = "yes" if row["regions"] == row["pp_regions"] else "NO"
            rows.append(row)
            print(f"  N_p={N_p}: ours {row.get('seconds', row.get('error'))}, ppopt "
                  f"{row.get('pp_seconds', row.get('pp_error'))}", file=sys.stderr, flush=True)
    finally:
        for worker in workers.values():
            worker.close()
    last = rows[-1]
    summary = {"ppopt_algorithm": algorithm, "ours_limit_s": limit, "ppopt_limit_s": ppopt_limit,
               "largest_N_p": last["N_p"], "largest_seconds": last.get("seconds"),
               "largest_ratio": last.get("ratio"),
               "errors": [f"N_p={r['N_p']}: {r['error']}" for r in rows if "error" in r],
               "tree_errors": [f"N_p={r['N_p']}: {r['tree_error']}" for r in rows if "tree_error" in r],
               "ppopt_errors": [f"N_p={r['N_p']}: {r['pp_error']}" for r in rows if "pp_error" in r]}
    if last["N_p"] == 8:
        secs, ratio = last.get("seconds"), last.get("ratio")
        summary["target_under_1s"] = isinstance(secs, float) and secs < TARGET_SECONDS
        summary["target_50x"] = (isinstance(ratio, float) and ratio >= TARGET_RATIO) or (
            isinstance(ratio, str) and float(ratio[1:]) >= TARGET_RATIO)
    name = "empsc" if algorithm == PPOPT_ALGORITHM else f"empsc_{algorithm}"
    write_table(name, COLUMNS, rows, [f"{k}: {v}" for k, v in summary.items()], out_dir)
    payload = {"summary": summary, "rows": rows}
    (out_dir / f"{name}.json").write_text(json.dumps(payload, indent=1, default=str))
    return {"summary": summary, "rows": rows}


def _cli() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--horizons", type=str, default=None, help="e.g. 2-8 or 2,4,8")
    parser.add_argument("--limit", type=float, default=None, help="our time limit per horizon (s)")
    parser.add_argument("--ppopt-limit", type=float, default=None, help="ppopt's limit per horizon (s)")
    parser.add_argument("--points", type=int, default=None)
    parser.add_argument("--only", choices=("ours", "ppopt"), default=None)
    parser.add_argument("--ppopt-algorithm", default=PPOPT_ALGORITHM)
    args = parser.parse_args()
    horizons = None
    if args.horizons:
        horizons = []
        for part in args.horizons.split(","):
            lo, _, hi = part.partition("-")
            horizons += list(range(int(lo), int(hi or lo) + 1))
        horizons = tuple(horizons)
    main(args.quick, horizons=horizons, limit=args.limit, ppopt_limit=args.ppopt_limit,
         n_points=args.points, only=args.only, algorithm=args.ppopt_algorithm)


if __name__ == "__main__":
    _cli()
