"""Online evaluation of the EMPSC law (applied outputs only) against daqp and piqp, in one run.

    .venv/bin/python -m tests.benchmarks.bench_online_eval [--horizon 8] [--points 2000]
                                                           [--batch 1000000] [--repeats 15] [--quick]

The law is ``solve(build_empsc_problem(N_p), outputs=APPLIED_OUTPUTS)`` (u_c and U_0, from which
i_q_ref = U_0 − u_c). At the same σ, taken uniform in the parameter set (u_c1 ≤ u_c2), it measures:

* ``law(σ)``: single-point Python evaluation (F test, tree look-up, affine law), σ an ndarray row,
  u a new ndarray: the contract of ``ExplicitLaw.__call__``;
* ``law.point(σ)``: the same generated evaluator returning u as a tuple of floats;
* ``daqp.solve``: the online QP from scratch at each σ (q = f + Fσ, h = b + Bσ computed per call);
* ``daqp.Model``: one workspace, ``update(f, bupper)`` + ``solve()`` per σ (warm-started);
* ``piqp``: one ``DenseSolver``, ``update(c, h_u)`` + ``solve()`` per σ, default tolerances;
* ``law.evaluate``: batch evaluation, points per second.

The single-point methods are timed in ``repeats`` rounds, each round one pass of every method over
the same points in turn, so that a burst of load on the shared machine hits all of them alike; each
method's time is its best pass, in CPU time of this process (all of them run on one thread), per
point. ``law_speedup`` and ``point_speedup`` are a method's time over law(σ)'s and law.point(σ)'s.
The batch is timed in wall clock and in CPU time (``batch_points_per_cpu_s``). Every solver's
applied outputs are compared with the law's (max abs difference). The generated evaluator is built
(and timed, ``evaluator_seconds``, with its source size) before the timed passes. Targets (issue 2
§5): single point ≥ 4× faster than daqp and piqp; batch ≥ 1e6 points/s. Writes
``out/bench/online_eval.{csv,md,json}``, with the machine's load average at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from tests.benchmarks import OUT_DIR, write_table

FULL_HORIZON = 8
QUICK_HORIZON = 2
FULL_POINTS = 2000
QUICK_POINTS = 200
FULL_BATCH = 1_000_000
QUICK_BATCH = 10_000
#: Passes of the batch (each of n_batch points) per clock.
BATCH_REPEATS = 3
TARGET_RATIO = 4.0
TARGET_BATCH = 1e6
COLUMNS = ("method", "us_per_point", "law_speedup", "point_speedup", "max_diff", "failures")


def sample_parameter_set(problem, rng: np.random.Generator, count: int) -> np.ndarray:
    """σ uniform in the box with u_c1 ≤ u_c2 (the two are sorted), i.e. inside A_θ σ ≤ b_θ."""
    sigma = rng.uniform(problem.theta_min, problem.theta_max, size=(count, problem.ntheta))
    sigma[:, 4:6] = np.sort(sigma[:, 4:6], axis=1)
    return sigma


def _best(fn, repeats: int, clock=time.perf_counter) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeats):
        start = clock()
        out = fn()
        best = min(best, clock() - start)
    return best, out


def _interleaved_best(methods: dict, rounds: int) -> dict[str, tuple[float, object]]:
    """Best CPU seconds of each method's pass (and its last output) over ``rounds`` rounds, each round
    running every method once in turn."""
    best: dict[str, tuple[float, object]] = {name: (np.inf, None) for name in methods}
    for _ in range(rounds):
        for name, fn in methods.items():
            start = time.process_time()
            out = fn()
            best[name] = (min(best[name][0], time.process_time() - start), out)
    return best


def main(quick: bool = False, *, horizon: int | None = None, n_points: int | None = None,
         n_batch: int | None = None, repeats: int = 15) -> dict:
    """Run the benchmark; ``quick``: N_p = 2, 200 points, batch of 10 000, output in out/bench/quick."""
    import daqp
    import piqp

    from services.control.empsc import APPLIED_OUTPUTS, build_empsc_problem
    from services.explicit import SolverSettings, solve
    from services.explicit._settings import MEMBERSHIP_TOL
    from services.explicit.codegen import python_source

    N_p = horizon or (QUICK_HORIZON if quick else FULL_HORIZON)
    n_points = n_points or (QUICK_POINTS if quick else FULL_POINTS)
    n_batch = n_batch or (QUICK_BATCH if quick else FULL_BATCH)
    out_dir = OUT_DIR / "quick" if quick else OUT_DIR
    outputs = list(APPLIED_OUTPUTS)
    problem = build_empsc_problem(N_p=N_p)
    start = time.perf_counter()
    law = solve(problem, outputs=outputs, settings=SolverSettings(time_limit=300.0))
    solve_seconds = time.perf_counter() - start
    start = time.perf_counter()
    depth = law.depth  # builds the search tree, so that no timed pass below includes it
    tree_seconds = time.perf_counter() - start
    source_chars = len(python_source(law.tree, law.laws_K, law.laws_k, law.A_F, law.b_F + MEMBERSHIP_TOL))
    start = time.perf_counter()
    law.point(problem.theta_min)  # generates and compiles the evaluator, as the runtime does on load
    evaluator_seconds = time.perf_counter() - start
    law(problem.theta_min)  # the ndarray-returning twin

    rng = np.random.default_rng(0)
    sigma = sample_parameter_set(problem, rng, n_points)
    H = np.array(problem.H)
    f, F = np.array(problem.f), np.array(problem.F)
    A, b, B = np.array(problem.A), np.array(problem.b), np.array(problem.B)
    H_f, A_f = np.asfortranarray(H), np.asfortranarray(A)

    def run_law():
        return [law(s) for s in sigma]

    def run_point():
        return [law.point(s) for s in sigma]

    def run_daqp_solve():
        return [daqp.solve(H, f + F @ s, A, b + B @ s) for s in sigma]

    model = daqp.Model()
    model.setup(H, f + F @ sigma[0], A, b + B @ sigma[0])

    def run_daqp_model():
        out = []
        for s in sigma:
            model.update(f=f + F @ s, bupper=b + B @ s)
            out.append(model.solve())
        return out

    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.setup(H_f, f + F @ sigma[0], None, None, A_f, None, b + B @ sigma[0])

    def run_piqp():
        out = []
        for s in sigma:
            solver.update(c=f + F @ s, h_u=b + B @ s)
            status = solver.solve()
            out.append((np.array(solver.result.x), status))
        return out

    def as_array(values: list) -> np.ndarray:
        return np.array([np.full(len(outputs), np.nan) if v is None else v for v in values])

    timed = _interleaved_best({"law": run_law, "point": run_point, "daqp.solve": run_daqp_solve,
                               "daqp.Model": run_daqp_model, "piqp": run_piqp}, repeats)
    t_law, law_values = timed["law"]
    law_values = as_array(law_values)
    t_point, point_values = timed["point"]
    rows: list[dict] = []

    def add(name: str, seconds: float, values: np.ndarray, failures: int) -> None:
        diff = np.abs(values - law_values)
        rows.append({"method": name, "us_per_point": 1e6 * seconds / n_points,
                     "law_speedup": seconds / t_law, "point_speedup": seconds / t_point,
                     "max_diff": float(np.nanmax(diff)), "failures": failures})

    add("law(σ)", t_law, law_values, int(np.isnan(law_values).any(axis=1).sum()))
    point_values = as_array(point_values)
    add("law.point(σ)", t_point, point_values, int(np.isnan(point_values).any(axis=1).sum()))

    for name in ("daqp.solve", "daqp.Model"):
        t, res = timed[name]
        add(name, t, np.array([r[0][outputs] for r in res]), sum(r[2] < 1 for r in res))
    t, res = timed["piqp"]
    add("piqp", t, np.array([r[0][outputs] for r in res]),
        sum(r[1] != piqp.Status.PIQP_SOLVED for r in res))

    batch = sample_parameter_set(problem, rng, n_batch)
    law.evaluate(batch[:1000])
    batch_repeats = max(1, min(repeats, BATCH_REPEATS))
    t_batch, batch_values = _best(lambda: law.evaluate(batch), batch_repeats)
    rate = n_batch / t_batch
    # The same in CPU time of this process, which other load on the shared machine inflates less.
    cpu_batch, _ = _best(lambda: law.evaluate(batch), batch_repeats, clock=time.process_time)
    rows.append({"method": f"law.evaluate ×{n_batch}", "us_per_point": 1e6 * t_batch / n_batch,
                 "law_speedup": None, "point_speedup": None, "max_diff": None,
                 "failures": int(np.isnan(batch_values).any(axis=1).sum())})

    online = rows[2:5]
    fastest_online = min(r["law_speedup"] for r in online)
    fastest_online_point = min(r["point_speedup"] for r in online)
    summary = {
        "N_p": N_p, "regions": law.n_regions, "laws": law.n_laws, "depth": depth,
        "solve_seconds": solve_seconds, "tree_seconds": tree_seconds,
        "evaluator_seconds": evaluator_seconds, "evaluator_source_chars": source_chars,
        "points": n_points,
        "single_us": 1e6 * t_law / n_points, "point_us": 1e6 * t_point / n_points,
        "speedup_vs_fastest_online": fastest_online,
        "target_4x_met": bool(fastest_online >= TARGET_RATIO),
        "point_speedup_vs_fastest_online": fastest_online_point,
        "target_4x_met_point": bool(fastest_online_point >= TARGET_RATIO),
        "batch_points_per_s": rate, "target_1e6_met": bool(rate >= TARGET_BATCH),
        "batch_points_per_cpu_s": n_batch / cpu_batch,
        # The 1-minute load average at the end: other work on the shared machine, for the record.
        "load_average": os.getloadavg()[0],
    }
    write_table("online_eval", COLUMNS, rows, [f"{k}: {v}" for k, v in summary.items()], out_dir)
    (out_dir / "online_eval.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1,
                                                         default=str))
    return {"summary": summary, "rows": rows}


def _cli() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--horizon", type=int, default=None)
    parser.add_argument("--points", type=int, default=None)
    parser.add_argument("--batch", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    main(args.quick, horizon=args.horizon, n_points=args.points, n_batch=args.batch, repeats=args.repeats)


if __name__ == "__main__":
    _cli()
