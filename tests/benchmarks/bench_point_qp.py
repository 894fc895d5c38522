"""The exploration's point solves on MPQP1: the compiled dual active-set QP against piqp, in one run.

    .venv/bin/python -m tests.benchmarks.bench_point_qp [--points 300] [--problems 2,7,11,24,47,74] [--quick]

At the same random s ∈ [−1, 1]^nθ of each scaled problem it times, interleaved in rounds (best CPU time
per pass, per point):

* ``dual``: ``services.explicit.dual_qp.DualActiveSetQP`` (status, z, active set, certificate);
* ``piqp``: ``services.explicit.online.PointSolver`` (piqp at tight tolerances, and its LP where piqp
  gives no verdict), the fallback the exploration used for every point before.

It counts the dual method's verdicts (optimal, infeasible, unsettled), how many of its infeasible
verdicts the certificate check proves (``FeasibilityTest.proves_infeasible``), and its disagreements
with piqp: feasibility verdicts that differ, and optima farther than 1e-6 (relative) from piqp's that are
not cheaper than piqp's and feasible (piqp at 1e-11 can stop short of the optimum). Writes
``out/bench/point_qp.{csv,md,json}``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from tests.benchmarks import OUT_DIR, write_table

FULL_PROBLEMS = (2, 7, 11, 24, 47, 74)
QUICK_PROBLEMS = (14,)
FULL_POINTS = 300
QUICK_POINTS = 20
ROUNDS = 3
#: Relative distance from piqp's z beyond which two optima are compared by cost.
REL_TOL = 1e-6
#: Slack on cost and feasibility when deciding that the dual optimum is at least as good as piqp's.
COST_SLACK = 1e-9
COLUMNS = ("problem", "nz", "m", "ntheta", "dual_us", "piqp_us", "piqp_over_dual", "optimal", "infeasible",
           "proven", "unsettled", "feasibility_disagree", "worse_optimum")


def _one_problem(index: int, problem, n_points: int, seed: int) -> dict:
    from services.explicit.dual_qp import INFEASIBLE, OPTIMAL, UNSETTLED, DualActiveSetQP
    from services.explicit.online import PointSolver

    p, _, _ = problem.scaled()
    dual, piqp = DualActiveSetQP(p), PointSolver(p)
    points = np.random.default_rng(seed).uniform(-1, 1, (n_points, p.ntheta))
    dual(points[0])  # compiles on first use
    best = {"dual": np.inf, "piqp": np.inf}
    results: dict[str, list] = {}
    for _ in range(ROUNDS):
        for name, solver in (("dual", dual), ("piqp", piqp)):
            start = time.process_time()
            out = [solver(s) for s in points]
            best[name] = min(best[name], time.process_time() - start)
            results[name] = out
    statuses = [r.status for r in results["dual"]]
    proven = sum(r.status == INFEASIBLE and piqp.feasible.proves_infeasible(r.certificate, s)
                 for r, s in zip(results["dual"], points, strict=True))
    disagree = worse = 0
    for r, z, s in zip(results["dual"], results["piqp"], points, strict=True):
        if r.status == UNSETTLED:
            continue
        if (r.status == OPTIMAL) != (z is not None):
            disagree += 1
        elif r.status == OPTIMAL and np.abs(r.z - z).max() > REL_TOL * (1 + np.abs(z).max()):
            slack = float((p.A @ r.z - p.b - p.B @ s).max())
            if p.objective(r.z, s) > p.objective(z, s) + COST_SLACK * (1 + abs(p.objective(z, s))) or \
                    slack > COST_SLACK * (1 + np.abs(p.b + p.B @ s).max()):
                worse += 1
    dual_us, piqp_us = 1e6 * best["dual"] / n_points, 1e6 * best["piqp"] / n_points
    return {"problem": f"mpqp1-{index:03d}", "nz": p.nz, "m": p.m, "ntheta": p.ntheta,
            "dual_us": round(dual_us, 2), "piqp_us": round(piqp_us, 2),
            "piqp_over_dual": round(piqp_us / dual_us, 1), "optimal": statuses.count(OPTIMAL),
            "infeasible": statuses.count(INFEASIBLE), "proven": int(proven),
            "unsettled": statuses.count(UNSETTLED), "feasibility_disagree": disagree, "worse_optimum": worse}


def main(quick: bool = False, *, problems: tuple[int, ...] | None = None,
         n_points: int | None = None) -> dict:
    from tests.benchmarks.mpqp1 import load_mpqp1

    problems = problems or (QUICK_PROBLEMS if quick else FULL_PROBLEMS)
    n_points = n_points or (QUICK_POINTS if quick else FULL_POINTS)
    records = load_mpqp1()
    rows = [_one_problem(i, records[i - 1].problem, n_points, seed=i) for i in problems]
    summary = {
        "points_per_problem": n_points,
        "dual_us_mean": float(np.mean([r["dual_us"] for r in rows])),
        "piqp_us_mean": float(np.mean([r["piqp_us"] for r in rows])),
        "unsettled": int(sum(r["unsettled"] for r in rows)),
        "feasibility_disagree": int(sum(r["feasibility_disagree"] for r in rows)),
        "worse_optimum": int(sum(r["worse_optimum"] for r in rows)),
    }
    write_table("point_qp", COLUMNS, rows, [f"- {k}: {v}" for k, v in summary.items()])
    (OUT_DIR / "point_qp.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    return {"summary": summary, "rows": rows}


def _cli() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--points", type=int, default=None)
    parser.add_argument("--problems", type=str, default=None, help="1-based indices, e.g. 2,7,11")
    args = parser.parse_args()
    problems = tuple(int(x) for x in args.problems.split(",")) if args.problems else None
    main(args.quick, problems=problems, n_points=args.points)


if __name__ == "__main__":
    _cli()
