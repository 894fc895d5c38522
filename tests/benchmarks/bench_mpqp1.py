"""MPQP1 (100 mp-QPs): ``services.explicit.solve`` against ppopt, side by side in one run.

    .venv/bin/python -m tests.benchmarks.bench_mpqp1 [--limit 100] [--points 200] [--problems 1,2,3]
                                                     [--only ours|ppopt] [--ppopt-algorithm NAME] [--quick]
                                                     [--tree-limit 30] [--processes 2]

For every problem, each solver runs in its own worker process (``tests.benchmarks.TimedWorker``)
with the same per-problem time limit: ours through ``SolverSettings.time_limit``, ppopt (which has
no limit of its own) by killing its worker. Times are measured inside the workers around the solve
alone. Each finished solution is then evaluated at the same random θ in the box and compared with
piqp at tight tolerances (``tests.explicit.oracle``): the max relative error over the points where
both are feasible, and the number of points where they disagree about feasibility (points within
1e-7 of the feasible set's boundary, by an LP margin, are not counted). Our law is also checked at
up to 100 of its region centres. Where a value differs from piqp's by more than 1e-6, the KKT residuals
of both decide who is off: ``piqp_off`` counts the points where ours is KKT-exact and piqp's is not,
``own_err`` is the max error over the rest (``pp_`` alike for ppopt).

``--processes 2`` runs ours with ``SolverSettings.processes = 2`` (a second process builds regions
ahead), so on two cores; ppopt stays serial.

Writes ``out/bench/mpqp1.{csv,md,json}`` (``mpqp1_<only>`` with --only, ``_p2`` with --processes 2)
and prints the table,
the totals, the ratio of total times over the problems both finished, and region-count agreement.
Targets (issue 2 §5): every problem within 100 s, ≥ 95 within 10 s, total ≥ 10× below ppopt,
the same region count wherever ppopt finishes.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

from tests.benchmarks import (
    OUT_DIR,
    PPOPT_ALGORITHM,
    PPOPT_SOLVERS,
    TimedWorker,
    check_against_piqp,
    ppopt_available,
    problem_to_dict,
    tree_row,
    write_table,
)
from tests.benchmarks.mpqp1 import load_mpqp1

FULL_LIMIT = 100.0
FULL_POINTS = 200
QUICK_PROBLEMS = (39, 20, 3)
QUICK_LIMIT = 30.0
QUICK_POINTS = 30
#: Hard limit on building the search tree of one law (s), on top of the solve's limit.
TREE_LIMIT = 30.0
#: Our worker's warm-up problem: one whose exploration reaches every compiled kernel (nθ = 7, 679
#: regions, ~0.3 s). From the smallest problem (#39, nθ = 1) the next solve still compiled ~7 s of
#: kernels in a fresh clone, all of it counted in MPQP1 #1's time (7.6 s against 1.0 s).
OURS_WARMUP_PROBLEM = 21
#: Share of the warm-up worker's timeout given to our solve's own time limit, so that the solver's
#: TimeLimitExceeded, not the worker's kill, ends a warm-up that runs long.
OURS_WARMUP_LIMIT_SHARE = 0.9
COLUMNS = ("problem", "nz", "m", "ntheta", "regions", "laws", "seconds", "depth", "tree_seconds",
           "tree_wrong", "max_err", "piqp_off", "own_err", "mismatch",
           "pp_regions", "pp_seconds", "pp_max_err", "pp_piqp_off", "pp_own_err", "pp_mismatch",
           "same_regions", "oracle_failures", "notes")


def _warmup(name: str, problem: dict, limit: float, processes: int = 1) -> tuple[str, dict, float]:
    """An untimed solve of a small problem: imports, numba JIT, solver start-up. Ours runs without the
    benchmark's limit, which the compilation of a fresh clone (~40 s) would cut short."""
    timeout = max(120.0, 2 * limit)
    kwargs = {"problem": problem, "points": np.zeros((0, problem["theta_min"].size))}
    if name == "ours":
        kwargs.update(time_limit=OURS_WARMUP_LIMIT_SHARE * timeout, processes=processes)
    return name, kwargs, timeout


def run(problems: list, limit: float, n_points: int, which: tuple[str, ...], seed: int = 0,
        partial: pathlib.Path | None = None, algorithm: str = PPOPT_ALGORITHM,
        tree_limit: float = TREE_LIMIT, processes: int = 1) -> list[dict]:
    """Both solvers on each problem; the rows so far are rewritten to ``partial`` after each one.
    ``tree_limit`` 0 skips the search trees; ``processes`` is ours (``SolverSettings.processes``)."""
    rng = np.random.default_rng(seed)
    rows = []
    smallest = problem_to_dict(min(problems, key=lambda p: p.problem.nz * p.problem.m).problem)
    warmups = {"ppopt": smallest, "ours": problem_to_dict(load_mpqp1()[OURS_WARMUP_PROBLEM - 1].problem)}
    workers = {name: TimedWorker(_warmup(name, warmups[name], limit, processes)) for name in which}
    try:
        for item in problems:
            p = item.problem
            data = problem_to_dict(p)
            points = rng.uniform(p.theta_min, p.theta_max, size=(n_points, p.ntheta))
            row: dict = {"problem": item.name, "nz": p.nz, "m": p.m, "ntheta": p.ntheta}
            wall = time.perf_counter()
            if "ppopt" in workers:
                res = workers["ppopt"].run("ppopt", limit, problem=data, points=points, algorithm=algorithm)
                if "error" in res:
                    row["pp_error"] = res["error"]
                else:
                    row.update(pp_regions=res["regions"], pp_seconds=res["seconds"])
                    chk = check_against_piqp(p, points, res["values"])
                    row.update(pp_max_err=chk["max_err"], pp_piqp_off=chk["piqp_off"],
                               pp_own_err=chk["max_err_unexplained"], pp_mismatch=chk["mismatch"])
                    row["oracle_failures"] = row.get("oracle_failures", 0) + chk["oracle_failures"]
            if "ours" in workers:
                res = workers["ours"].run("ours", 1.5 * limit + 30.0, problem=data, points=points,
                                          time_limit=limit, centres=100, processes=processes)
                if "error" in res:
                    row["error"] = res["error"]
                else:
                    row.update(regions=res["regions"], laws=res["laws"], seconds=res["seconds"])
                    chk = check_against_piqp(p, points, res["values"])
                    cchk = check_against_piqp(p, res["centre_points"], res["centre_values"])
                    row.update(max_err=max(chk["max_err"], cchk["max_err"]),
                               piqp_off=chk["piqp_off"] + cchk["piqp_off"],
                               own_err=max(chk["max_err_unexplained"], cchk["max_err_unexplained"]),
                               mismatch=chk["mismatch"] + cchk["mismatch"])
                    row["oracle_failures"] = (row.get("oracle_failures", 0) + chk["oracle_failures"]
                                              + cchk["oracle_failures"])
                    if tree_limit > 0:
                        row.update(tree_row(workers["ours"], tree_limit, points, res["values"]))
            if row.get("regions") is not None and row.get("pp_regions") is not None:
                row["same_regions"] = "yes" if row["regions"] == row["pp_regions"] else "NO"
            notes = [f"{who}: {row[key].split(':')[0]}"
                     for who, key in (("ours", "error"), ("tree", "tree_error"), ("ppopt", "pp_error"))
                     if key in row]
            row["notes"] = "; ".join(notes)
            rows.append(row)
            if partial is not None:
                partial.write_text(json.dumps(rows, indent=1, default=str))
            status = " ".join(f"{k}={row[k]}" for k in ("error", "pp_error") if k in row)
            print(f"  {item.name}: ours {row.get('seconds', '-')} s, ppopt {row.get('pp_seconds', '-')} s, "
                  f"wall {time.perf_counter() - wall:.1f} s {status}", file=sys.stderr, flush=True)
    finally:
        for worker in workers.values():
            worker.close()
    return rows


def summarise(rows: list[dict], limit: float, which: tuple[str, ...],
              algorithm: str = PPOPT_ALGORITHM) -> dict:
    summary: dict = {"problems": len(rows), "limit_s": limit, "ppopt_algorithm": algorithm,
                     "ppopt_solvers": PPOPT_SOLVERS}
    if "ours" in which:
        done = [r for r in rows if r.get("seconds") is not None]
        summary.update(
            ours_finished=len(done), ours_total_s=sum(r["seconds"] for r in done),
            ours_within_10s=sum(r["seconds"] <= 10.0 for r in done),
            ours_within_100s=sum(r["seconds"] <= 100.0 for r in done),
            ours_max_err=max([r["max_err"] for r in done], default=None),
            ours_max_err_not_piqp=max([r["own_err"] for r in done], default=None),
            ours_points_piqp_off=sum(r["piqp_off"] for r in done),
            ours_mismatch=sum(r["mismatch"] for r in done),
            ours_tree_total_s=sum(r.get("tree_seconds", 0.0) for r in done),
            ours_tree_failed=[f"{r['problem']}: {r['tree_error']}" for r in rows if "tree_error" in r],
            ours_tree_wrong_points=sum(r.get("tree_wrong", 0) for r in done),
            ours_failed=[f"{r['problem']}: {r['error']}" for r in rows if "error" in r],
        )
    if "ppopt" in which:
        done = [r for r in rows if r.get("pp_seconds") is not None]
        summary.update(
            ppopt_finished=len(done), ppopt_total_s=sum(r["pp_seconds"] for r in done),
            ppopt_max_err=max([r["pp_max_err"] for r in done], default=None),
            ppopt_max_err_not_piqp=max([r["pp_own_err"] for r in done], default=None),
            ppopt_mismatch=sum(r["pp_mismatch"] for r in done),
            ppopt_failed=[f"{r['problem']}: {r['pp_error']}" for r in rows if "pp_error" in r],
        )
    if "ours" in which and "ppopt" in which:
        both = [r for r in rows if r.get("seconds") is not None and r.get("pp_seconds") is not None]
        ours_t = sum(r["seconds"] for r in both)
        pp_t = sum(r["pp_seconds"] for r in both)
        summary.update(
            both_finished=len(both), both_ours_total_s=ours_t, both_ppopt_total_s=pp_t,
            ratio_ppopt_over_ours=(pp_t / ours_t) if ours_t > 0 else None,
            same_regions=sum(r["regions"] == r["pp_regions"] for r in both),
            different_regions=[f"{r['problem']}: ours {r['regions']} ppopt {r['pp_regions']}"
                               for r in both if r["regions"] != r["pp_regions"]],
            # ppopt timed out (killed at the limit) where we finished: its time is at least the limit.
            ppopt_timeouts_we_finished=sum(r.get("pp_error") == "timeout" and r.get("seconds") is not None
                                           for r in rows),
        )
    return summary


def main(quick: bool = False, *, problems: list[int] | None = None, limit: float | None = None,
         n_points: int | None = None, only: str | None = None, out_dir: pathlib.Path | None = None,
         algorithm: str = PPOPT_ALGORITHM, tree_limit: float = TREE_LIMIT, processes: int = 1) -> dict:
    """Run the benchmark; ``quick``: 3 small problems, 30 s limit, 30 points, output in out/bench/quick."""
    which = ("ppopt", "ours") if only is None else (only,)
    if "ppopt" in which and not ppopt_available():
        print("ppopt is not installed (the 'bench' extra): its side is skipped", file=sys.stderr)
        which = tuple(w for w in which if w != "ppopt")
    limit = limit if limit is not None else (QUICK_LIMIT if quick else FULL_LIMIT)
    n_points = n_points if n_points is not None else (QUICK_POINTS if quick else FULL_POINTS)
    chosen = problems if problems is not None else (list(QUICK_PROBLEMS) if quick else None)
    everything = load_mpqp1()
    selected = everything if chosen is None else [everything[i - 1] for i in chosen]
    out_dir = out_dir if out_dir is not None else (OUT_DIR / "quick" if quick else OUT_DIR)
    start = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    name = "mpqp1" if only is None else f"mpqp1_{only}"
    if algorithm != PPOPT_ALGORITHM and "ppopt" in which:
        name += f"_{algorithm}"
    if processes != 1:
        name += f"_p{processes}"
    rows = run(selected, limit, n_points, which, partial=out_dir / f"{name}.partial.json",
               algorithm=algorithm, tree_limit=tree_limit, processes=processes)
    summary = {"ours_processes": processes, **summarise(rows, limit, which, algorithm)}
    summary["wall_s"] = time.perf_counter() - start
    notes = [f"{k}: {v}" for k, v in summary.items()]
    write_table(name, COLUMNS, rows, notes, out_dir)
    payload = {"summary": summary, "rows": rows}
    (out_dir / f"{name}.json").write_text(json.dumps(payload, indent=1, default=str))
    return {"summary": summary, "rows": rows}


def _cli() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--limit", type=float, default=None, help="seconds per problem and solver")
    parser.add_argument("--points", type=int, default=None, help="random θ checked per problem")
    parser.add_argument("--problems", type=str, default=None, help="1-based indices, e.g. 1,2,3 or 1-20")
    parser.add_argument("--only", choices=("ours", "ppopt"), default=None)
    parser.add_argument("--ppopt-algorithm", default=PPOPT_ALGORITHM,
                        help="a name of ppopt's mpqp_algorithm enum, e.g. geometric, combinatorial_graph")
    parser.add_argument("--tree-limit", type=float, default=TREE_LIMIT,
                        help="seconds to build each search tree; 0 skips the trees")
    parser.add_argument("--processes", type=int, choices=(1, 2), default=1,
                        help="ours: SolverSettings.processes (2: a second process builds regions ahead)")
    args = parser.parse_args()
    problems = None
    if args.problems:
        problems = []
        for part in args.problems.split(","):
            lo, _, hi = part.partition("-")
            problems += list(range(int(lo), int(hi or lo) + 1))
    main(args.quick, problems=problems, limit=args.limit, n_points=args.points, only=args.only,
         algorithm=args.ppopt_algorithm, tree_limit=args.tree_limit, processes=args.processes)


if __name__ == "__main__":
    _cli()
