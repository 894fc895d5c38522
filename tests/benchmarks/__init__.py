"""Benchmarks of empc, run by ``make bench`` (``python -m tests.benchmarks.run_all``).

Convention: every ``bench_*.py`` module here has ``main(quick: bool = False) -> dict`` that prints a
table and returns its results; ``quick=True`` is a tiny smoke size, run by ``test_smoke.py`` in
``make test``. Each module also runs on its own: ``python -m tests.benchmarks.bench_<name>``.

This package also holds the small harness the mp-QP benchmarks share:

* :class:`TimedWorker`: a child process that runs one job at a time under a hard timeout, killed and
  restarted when a job overruns, so a hanging solver cannot stall a run;
* :func:`ppopt_available`, :func:`ppopt_job`, :func:`ours_job`: the two solvers as worker jobs, each
  timed inside the worker and evaluated at the given check points afterwards (not timed);
* :func:`check_against_piqp`: solver values at sample points against the piqp oracle;
* :func:`write_table`: a fixed-width table on stdout, and the same rows as CSV and markdown files.
"""

from __future__ import annotations

import csv
import importlib.util
import multiprocessing
import os
import pathlib
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT_DIR = REPO_ROOT / "out" / "bench"

#: ppopt's fastest serial mp-QP algorithm on MPQP1 here (geometric, Spjøtvold et al.); measured
#: against 'graph' and 'combinatorial', which took 20× and 200× longer on mpqp1-003.
PPOPT_ALGORITHM = "geometric"
#: ppopt sub-solvers: gurobi is its only LP back end installed (cvxopt/glpk is not; gurobipy's
#: size-limited license covers these LPs), daqp its fastest QP back end.
PPOPT_SOLVERS = {"lp": "gurobi", "qp": "daqp"}


def ppopt_available() -> bool:
    return importlib.util.find_spec("ppopt") is not None


# -- problems as plain data (what crosses the process boundary) ---------------------------------

def problem_to_dict(problem: Any) -> dict[str, np.ndarray | None]:
    names = ("H", "f", "F", "A", "b", "B", "theta_min", "theta_max", "A_theta", "b_theta")
    data = {name: np.array(getattr(problem, name)) for name in names}
    if data["A_theta"] is not None and data["A_theta"].size == 0:
        data["A_theta"] = data["b_theta"] = None
    return data


def problem_from_dict(data: dict[str, np.ndarray | None]) -> Any:
    from services.explicit import MPQP

    return MPQP(**data)


# -- the jobs ------------------------------------------------------------------------------------

def ppopt_job(problem: dict, points: np.ndarray, algorithm: str = PPOPT_ALGORITHM,
              solvers: dict[str, str] | None = None) -> dict:
    """Build ppopt's MPQP_Program and solve it; time both; then evaluate the solution at ``points``.

    ppopt's form: min ½xᵀQx + θᵀHᵀx + cᵀx  s.t.  A x ≤ b + Fθ,  A_t θ ≤ b_t  (so its H is our F
    and its F is our B). Its setup (redundancy removal by LP) is part of its solve time.
    """
    from ppopt.mp_solvers.solve_mpqp import mpqp_algorithm, solve_mpqp
    from ppopt.mpqp_program import MPQP_Program
    from ppopt.solver import Solver

    ntheta = problem["theta_min"].size
    A_t = [np.eye(ntheta), -np.eye(ntheta)]
    b_t = [problem["theta_max"], -problem["theta_min"]]
    if problem["A_theta"] is not None:
        A_t.append(problem["A_theta"])
        b_t.append(problem["b_theta"])
    start = time.perf_counter()
    program = MPQP_Program(
        np.array(problem["A"], dtype=float), problem["b"].reshape(-1, 1).astype(float),
        problem["f"].reshape(-1, 1).astype(float), np.array(problem["F"], dtype=float),
        np.array(problem["H"], dtype=float), np.vstack(A_t), np.concatenate(b_t).reshape(-1, 1),
        np.array(problem["B"], dtype=float), solver=Solver(dict(solvers or PPOPT_SOLVERS)),
    )
    setup = time.perf_counter() - start
    solution = solve_mpqp(program, mpqp_algorithm[algorithm])
    seconds = time.perf_counter() - start
    values = np.full((len(points), problem["H"].shape[0]), np.nan)
    for i, theta in enumerate(points):
        z = solution.evaluate(np.asarray(theta, dtype=float).reshape(-1, 1))
        if z is not None:
            values[i] = np.asarray(z, dtype=float).reshape(-1)
    return {"regions": len(solution.critical_regions), "seconds": seconds, "setup_seconds": setup,
            "values": values}


#: The law of the last ``ours`` job, kept in the worker for ``ours_tree``.
_LAST: dict[str, Any] = {}


def _partition_values(law: Any, points: np.ndarray) -> np.ndarray:
    """z*(θ) (applied outputs) by brute-force point location over ``law.regions``: no search tree.

    Each point takes the law of the region it violates least (scaled distance); a point outside the
    law's feasible set, or farther than 1e-7 (scaled) from every region, gets NaN. The least violation,
    not the first region within 1e-7, because regions thinner than that exist (MPQP1 #77: radius
    7e-8), and a neighbour's law extended across one of them is off by up to 3e-5.
    """
    from services.explicit._settings import MEMBERSHIP_TOL

    outputs = list(law.outputs)
    values = np.full((len(points), len(outputs)), np.nan)
    if not len(points):
        return values
    inside = np.all(points @ law.A_F.T <= law.b_F + MEMBERSHIP_TOL, axis=1)
    d = 0.5 * (np.asarray(law.problem.theta_max) - np.asarray(law.problem.theta_min))
    best = np.full(len(points), np.inf)
    owner = np.full(len(points), -1)
    for number, region in enumerate(law.regions):
        norms = np.linalg.norm(region.A_r * d, axis=1)
        violation = np.max((points @ region.A_r.T - region.b_r) / norms, axis=1, initial=-np.inf)
        better = violation < best
        best[better] = violation[better]
        owner[better] = number
    located = inside & (best <= 1e-7)
    for number in np.unique(owner[located]):
        hit = located & (owner == number)
        region = law.regions[number]
        values[hit] = points[hit] @ region.K[outputs].T + region.k[outputs]
    return values


#: Region limit of the benchmark's solves, far above SolverSettings' default (10⁵): the MPQP1 targets
#: are times, and its largest problems were still unfinished at 97 000 regions.
BENCH_MAX_REGIONS = 2_000_000


def ours_job(problem: dict, points: np.ndarray, time_limit: float, outputs: Sequence[int] | None = None,
             max_regions: int = BENCH_MAX_REGIONS, centres: int = 0, processes: int = 1) -> dict:
    """``services.explicit.solve`` timed (the partition), then its regions evaluated at ``points`` by
    brute-force location (and, with ``centres`` > 0, at up to that many region Chebyshev centres,
    returned as ``centre_points``/``centre_values``). The search tree is left to :func:`ours_tree_job`."""
    from services.explicit import SolverSettings, solve

    mpqp = problem_from_dict(problem)
    settings = SolverSettings(max_regions=max_regions, time_limit=time_limit, processes=processes)
    _LAST.clear()
    start = time.perf_counter()
    law = solve(mpqp, outputs=outputs, settings=settings)
    seconds = time.perf_counter() - start
    _LAST["law"] = law
    points = np.asarray(points, dtype=float).reshape(-1, mpqp.ntheta)
    result = {"regions": law.n_regions, "laws": law.n_laws, "seconds": seconds,
              "values": _partition_values(law, points)}
    if centres:
        chosen = law.regions[:: max(1, len(law.regions) // centres)][:centres]
        cpoints = np.array([r.center for r in chosen]).reshape(-1, mpqp.ntheta)
        result["centre_points"] = cpoints
        result["centre_values"] = _partition_values(law, cpoints)
    return result


def ours_tree_job(points: np.ndarray) -> dict:
    """Build the search tree of the last ``ours`` law (timed), then ``law.evaluate`` at ``points``."""
    law = _LAST["law"]
    start = time.perf_counter()
    depth = law.depth
    seconds = time.perf_counter() - start
    values = law.evaluate(np.asarray(points, dtype=float).reshape(-1, law.problem.ntheta))
    return {"depth": depth, "tree_seconds": seconds, "values": values}


JOBS: dict[str, Callable[..., dict]] = {"ppopt": ppopt_job, "ours": ours_job, "ours_tree": ours_tree_job}


def _worker_main(conn: Any) -> None:  # pragma: no cover - runs in the child
    import warnings

    warnings.filterwarnings("ignore")
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # ppopt prints progress on stdout
    while True:
        message = conn.recv()
        if message is None:
            return
        name, kwargs = message
        try:
            result = JOBS[name](**kwargs)
        except Exception as exc:  # reported to the parent, which records it per problem
            result = {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:300] if str(exc) else ''}"}
        conn.send(result)


class TimedWorker:
    """One child process (spawned) that runs :data:`JOBS` one at a time, each under a hard timeout.

    ``warmup`` = (job name, kwargs, timeout) is run, untimed, every time a child starts (first use
    and after a kill), so imports and JIT compilation never land in a measured job.
    The main module of a program that uses it needs the ``if __name__ == "__main__":`` guard.
    """

    def __init__(self, warmup: tuple[str, dict, float] | None = None) -> None:
        self._context = multiprocessing.get_context("spawn")
        self._process: Any = None
        self._conn: Any = None
        self.warmup = warmup
        self.starts = 0

    def _start(self) -> None:
        parent, child = self._context.Pipe()
        # Not daemonic, so that a solve with processes=2 may start its helper; kill() and close() end it.
        self._process = self._context.Process(target=_worker_main, args=(child,), daemon=False)
        self._process.start()
        child.close()
        self._conn = parent
        self.starts += 1
        if self.warmup is not None:
            name, kwargs, timeout = self.warmup
            self._conn.send((name, kwargs))
            if not self._conn.poll(timeout):
                self.kill()
                raise RuntimeError(f"the {name} worker's warm-up took longer than {timeout:g} s")
            self._conn.recv()

    def run(self, name: str, timeout: float, **kwargs: Any) -> dict:
        """The job's result dict, ``{"error": "timeout"}`` after ``timeout`` s (the child is killed),
        or ``{"error": ...}`` when the job raised or the child died."""
        if self._process is None or not self._process.is_alive():
            self._start()
        self._conn.send((name, kwargs))
        if self._conn.poll(timeout):
            try:
                return self._conn.recv()
            except (EOFError, ConnectionResetError):
                self.close()
                return {"error": "worker died"}
        self.kill()
        return {"error": "timeout"}

    def kill(self) -> None:
        if self._process is not None:
            self._process.kill()
            self._process.join(5)
        self._process = None

    def close(self) -> None:
        if self._process is not None and self._process.is_alive():
            try:
                self._conn.send(None)
                self._process.join(5)
            except (BrokenPipeError, OSError):
                pass
        self.kill()

    def __enter__(self) -> TimedWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def tree_row(worker: TimedWorker, limit: float, points: np.ndarray, values: np.ndarray) -> dict:
    """Build the search tree of the worker's last law (``ours_tree``, killed after ``limit`` s) and
    evaluate it at ``points``: its depth and seconds, and ``tree_wrong``, the points where it does not
    give exactly the partition's ``values``; or ``tree_error``."""
    tree = worker.run("ours_tree", limit, points=points)
    if "error" in tree:
        return {"tree_error": tree["error"]}
    same = np.isnan(tree["values"]) == np.isnan(values)
    close = np.isclose(tree["values"], values, rtol=1e-9, atol=1e-9)
    wrong = int(np.sum(~np.all(same & (close | np.isnan(values)), axis=1)))
    return {"depth": tree["depth"], "tree_seconds": tree["tree_seconds"], "tree_wrong": wrong}


# -- checking against the oracle ----------------------------------------------------------------

#: Points closer than this (LP margin) to the feasible set's boundary are not judged on feasibility.
BOUNDARY_MARGIN = 1e-7
#: Relative difference from piqp above which a value is examined by its KKT residuals (issue 2: 1e-6).
EXAMINED_ERROR = 1e-6
#: KKT residual (``tests.explicit.oracle.kkt_residual``) of an optimiser taken as exact: for a strictly
#: convex QP the KKT point is the unique minimiser, so a value this close to it is right whatever piqp says.
KKT_EXACT = 1e-9


def check_against_piqp(problem: Any, points: np.ndarray, values: np.ndarray,
                       outputs: Sequence[int] | None = None) -> dict:
    """Compare solver values at ``points`` with piqp (``tests.explicit.oracle``).

    Returns the max relative error where both are feasible (over ``outputs`` of z, default all),
    the count of feasibility disagreements more than ``BOUNDARY_MARGIN`` from the boundary, how
    many points were compared, and at how many the oracle itself failed. Where the error exceeds
    ``EXAMINED_ERROR`` and all of z is compared, both optimisers' KKT residuals and costs decide:
    ``piqp_off`` counts the points where ours is KKT-exact (so feasible) and piqp's is either not
    KKT-exact or costs more, and ``max_err_unexplained`` is the max error over the other points (the
    error that is ours).
    """
    from tests.explicit.oracle import (
        PiqpOracle,
        feasibility_margin,
        kkt_residual,
        qp_at,
        qp_cost,
        relative_error,
        solve_qp,
    )

    oracle = PiqpOracle()
    selected = slice(None) if outputs is None else list(outputs)
    worst, unexplained, piqp_off, mismatch, compared, failures = 0.0, 0.0, 0, 0, 0, 0
    for theta, value in zip(points, values, strict=True):
        try:
            reference = solve_qp(problem, theta, oracle)
        except RuntimeError:  # the oracle could not decide this point: counted, not guessed
            failures += 1
            continue
        feasible = not np.any(np.isnan(value))
        if reference is not None and feasible:
            error = relative_error(value, reference[selected])
            qp = qp_at(problem, theta)
            worst = max(worst, error)
            if (error > EXAMINED_ERROR and outputs is None
                    and kkt_residual(problem, theta, value) <= KKT_EXACT
                    and (kkt_residual(problem, theta, reference) > KKT_EXACT
                         or qp_cost(qp, value) < qp_cost(qp, reference))):
                piqp_off += 1
            else:
                unexplained = max(unexplained, error)
            compared += 1
        elif (reference is not None) != feasible:
            if abs(feasibility_margin(problem, theta)) > BOUNDARY_MARGIN:
                mismatch += 1
    return {"max_err": worst, "max_err_unexplained": unexplained, "piqp_off": piqp_off, "mismatch": mismatch,
            "compared": compared, "oracle_failures": failures}


# -- tables --------------------------------------------------------------------------------------

def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        if value != value:  # NaN
            return "-"
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.3e}"
    return str(value)


def format_table(columns: Sequence[str], rows: Sequence[dict]) -> str:
    cells = [[_cell(row.get(c)) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(lines)


def write_table(name: str, columns: Sequence[str], rows: Sequence[dict], notes: Sequence[str] = (),
                out_dir: pathlib.Path | None = OUT_DIR) -> str:
    """Print the table (and notes), and write ``<out_dir>/<name>.csv`` and ``.md``; returns the text."""
    text = format_table(columns, rows)
    print(text)
    for note in notes:
        print(note)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        with open(out_dir / f"{name}.csv", "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(columns)
            for row in rows:
                writer.writerow([_cell(row.get(c)) for c in columns])
        md = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
        md += ["| " + " | ".join(_cell(row.get(c)) for c in columns) + " |" for row in rows]
        md += [""] + [f"- {n}" for n in notes]
        (out_dir / f"{name}.md").write_text("\n".join(md) + "\n")
    return text
