"""One process against two (``SolverSettings.processes``) on MPQP1 problems, alternating in one run.

    .venv/bin/python -m tests.benchmarks.bench_processes [--problems 97,61,88,28] [--rounds 2] [--quick]
        [--limit SECONDS]

Each round solves every problem with processes = 1, then = 2; a problem's time is its best over the
rounds, and the ratio is that of the two bests. It also reports whether the two-process partition was
the same, region for region and to the bit, in every round (it must be: the helper only spares work),
and the region counts of both (which may differ by regions whose Chebyshev radius lies within the LPs'
accuracy of ``RADIUS_TOL``). Needs two cores to mean anything. Writes ``out/bench/processes.{csv,md,json}``.

With ``--limit``, for problems too large to finish, each solve stops at that many seconds, and the
table gives instead the most regions each process count found within it (``regions_*``) and their
ratio; a solve that finishes sooner gives its full count and is marked finished. No fingerprints are
taken then. Writes ``out/bench/processes_limited.{csv,md,json}``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

from tests.benchmarks import BENCH_MAX_REGIONS, OUT_DIR, write_table

if TYPE_CHECKING:
    from services.explicit import SolverSettings

FULL_PROBLEMS = (97, 61, 88, 28)
QUICK_PROBLEMS = (1,)
FULL_ROUNDS = 2
QUICK_ROUNDS = 2
#: Seconds a solve may take (far above the problems' times: none is meant to stop).
SOLVE_LIMIT = 3600.0
#: Solved once, untimed, before the rounds: imports and compilation.
WARMUP_PROBLEM = 21
COLUMNS = ("problem", "nz", "m", "ntheta", "regions_1", "regions_2", "seconds_1", "seconds_2",
           "ratio_1_over_2", "same_partition_each_round")
LIMITED_COLUMNS = ("problem", "nz", "m", "ntheta", "limit_s", "regions_1", "regions_2",
                   "regions_ratio_2_over_1", "finished_1", "finished_2")


def _fingerprint(law) -> str:  # noqa: ANN001 - an ExplicitLaw
    """A hash of every number of every region, in the order found."""
    digest = hashlib.sha256()
    for r in law.regions:
        for part in (repr(r.active_set).encode(), r.A_r, r.b_r, r.K, r.k, r.center):
            digest.update(part if isinstance(part, bytes) else part.tobytes())
    return digest.hexdigest()


def main(quick: bool = False, *, problems: tuple[int, ...] | None = None,
         rounds: int | None = None, limit: float | None = None) -> dict:
    from services.explicit import SolverSettings, solve
    from tests.benchmarks.mpqp1 import load_mpqp1

    problems = problems or (QUICK_PROBLEMS if quick else FULL_PROBLEMS)
    rounds = rounds or (QUICK_ROUNDS if quick else FULL_ROUNDS)
    _check_limit(limit)
    records = load_mpqp1()
    solve(records[WARMUP_PROBLEM - 1].problem, settings=SolverSettings(processes=2))
    if limit is not None:
        return _within_limit(records, problems, rounds, limit, quick)
    best: dict[tuple[int, int], float] = {}
    regions: dict[tuple[int, int], int] = {}
    prints: dict[int, set[str]] = {i: set() for i in problems}
    for i, settings in _each_solve(problems, rounds, SOLVE_LIMIT):
        processes = settings.processes
        start = time.perf_counter()
        law = solve(records[i - 1].problem, settings=settings)
        seconds = time.perf_counter() - start
        best[i, processes] = min(best.get((i, processes), float("inf")), seconds)
        regions[i, processes] = law.n_regions
        if processes == 2:
            prints[i].add(_fingerprint(law))
        print(f"  mpqp1-{i:03d}, {processes} process(es): {law.n_regions} regions, {seconds:.2f} s",
              flush=True)
    rows = []
    for i in problems:
        p = records[i - 1].problem
        rows.append({"problem": f"mpqp1-{i:03d}", "nz": p.nz, "m": p.m, "ntheta": p.ntheta,
                     "regions_1": regions[i, 1], "regions_2": regions[i, 2],
                     "seconds_1": round(best[i, 1], 3), "seconds_2": round(best[i, 2], 3),
                     "ratio_1_over_2": round(best[i, 1] / best[i, 2], 3),
                     "same_partition_each_round": "yes" if len(prints[i]) == 1 else "NO"})
    total_1 = sum(best[i, 1] for i in problems)
    total_2 = sum(best[i, 2] for i in problems)
    summary = {"rounds": rounds, "total_s_1": round(total_1, 3), "total_s_2": round(total_2, 3),
               "ratio_total_1_over_2": round(total_1 / total_2, 3),
               "partition_differs_between_rounds": [r["problem"] for r in rows
                                                    if r["same_partition_each_round"] != "yes"]}
    out_dir = OUT_DIR / "quick" if quick else OUT_DIR
    write_table("processes", COLUMNS, rows, [f"{k}: {v}" for k, v in summary.items()], out_dir)
    (out_dir / "processes.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    return {"summary": summary, "rows": rows}


def _check_limit(limit: float | None) -> None:
    if limit is not None and not limit > 0:
        raise ValueError(f"--limit must be a positive number of seconds, got {limit}")


def _each_solve(problems: tuple[int, ...], rounds: int, limit: float) -> Iterator[tuple[int, SolverSettings]]:
    """(problem, settings) of each solve of a run: per round, every problem with 1 then 2 processes."""
    from services.explicit import SolverSettings

    for _ in range(rounds):
        for i in problems:
            for processes in (1, 2):
                yield i, SolverSettings(max_regions=BENCH_MAX_REGIONS, time_limit=limit, processes=processes)


def _within_limit(records: list, problems: tuple[int, ...], rounds: int, limit: float, quick: bool) -> dict:
    """The ``--limit`` run: the most regions each process count finds within ``limit`` seconds."""
    from services.explicit import TimeLimitExceeded, solve

    found: dict[tuple[int, int], int] = {}
    finished: dict[tuple[int, int], bool] = {}
    for i, settings in _each_solve(problems, rounds, limit):
        processes = settings.processes
        start = time.perf_counter()
        try:
            regions, done = solve(records[i - 1].problem, settings=settings).n_regions, True
        except TimeLimitExceeded as stopped:
            regions, done = stopped.regions_found, False
        found[i, processes] = max(found.get((i, processes), 0), regions)
        finished[i, processes] = finished.get((i, processes), False) or done
        print(f"  mpqp1-{i:03d}, {processes} process(es): {regions} regions"
              f"{'' if done else ' when stopped'}, {time.perf_counter() - start:.2f} s", flush=True)
    rows = []
    for i in problems:
        p = records[i - 1].problem
        rows.append({"problem": f"mpqp1-{i:03d}", "nz": p.nz, "m": p.m, "ntheta": p.ntheta, "limit_s": limit,
                     "regions_1": found[i, 1], "regions_2": found[i, 2],
                     "regions_ratio_2_over_1": round(found[i, 2] / found[i, 1], 3),
                     "finished_1": "yes" if finished[i, 1] else "no",
                     "finished_2": "yes" if finished[i, 2] else "no"})
    summary = {"rounds": rounds, "limit_s": limit, "regions_1": sum(found[i, 1] for i in problems),
               "regions_2": sum(found[i, 2] for i in problems)}
    out_dir = OUT_DIR / "quick" if quick else OUT_DIR
    write_table("processes_limited", LIMITED_COLUMNS, rows, [f"{k}: {v}" for k, v in summary.items()],
                out_dir)
    (out_dir / "processes_limited.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    return {"summary": summary, "rows": rows}


def _cli() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--problems", type=str, default=None, help="1-based indices, e.g. 97,61")
    parser.add_argument("--rounds", type=int, default=None)
    parser.add_argument("--limit", type=float, default=None,
                        help="stop each solve after this many seconds and compare the regions found")
    args = parser.parse_args()
    problems = tuple(int(x) for x in args.problems.split(",")) if args.problems else None
    try:
        _check_limit(args.limit)
    except ValueError as bad:  # a usage message, not a traceback
        parser.error(str(bad))
    main(args.quick, problems=problems, rounds=args.rounds, limit=args.limit)


if __name__ == "__main__":
    _cli()
