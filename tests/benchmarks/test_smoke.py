"""Smoke runs of every benchmark at its tiny size (``main(quick=True)``), so none of them can rot.

Timings are not judged here (benchmarks are not timed tests); what is checked is that each runs,
returns its results, and, for the mp-QP benchmarks, that the solutions they time are right.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.benchmarks import ppopt_available
from tests.benchmarks.bench_loop import BUS_ROUND_TRIPS, BUS_VARIANTS, runnable
from tests.benchmarks.run_all import benchmark_names, load

#: Max relative error of a solution against piqp in the quick runs.
REL_TOL = 1e-6


def test_every_benchmark_follows_the_convention():
    """Each bench_*.py has main(quick: bool = False) -> dict, so run_all and this file can run it."""
    names = benchmark_names()
    assert {"mpqp1", "empsc", "online_eval"} <= set(names)
    broken = []
    for name in names:
        try:
            load(name)
        except TypeError as exc:
            broken.append(str(exc))
    assert not broken, broken


@pytest.mark.parametrize("name", benchmark_names())
def test_quick_run(name):
    try:
        main = load(name)
    except TypeError as exc:
        pytest.fail(str(exc))
    result = main(quick=True)
    assert isinstance(result, dict) and result
    check = CHECKS.get(name)
    if check is not None:
        check(result)


def _check_mpqp1(result: dict) -> None:
    summary, rows = result["summary"], result["rows"]
    assert summary["problems"] == len(rows) == 3
    assert summary["ours_failed"] == [], summary["ours_failed"]
    for row in rows:
        assert row["max_err"] <= REL_TOL and row["mismatch"] == 0, row
    if ppopt_available():
        assert summary["ppopt_failed"] == [], summary["ppopt_failed"]
        assert summary["both_finished"] == 3 and summary["ratio_ppopt_over_ours"] > 0
        # These three small problems are non-degenerate: both solvers must find the same partition.
        assert summary["different_regions"] == [], summary["different_regions"]
    else:
        assert "ppopt_total_s" not in summary


def _check_empsc(result: dict) -> None:
    (row,) = result["rows"]
    assert row["N_p"] == 2 and "error" not in row, row
    assert row["max_err"] <= REL_TOL and row["mismatch"] == 0, row
    assert row["laws"] <= row["regions"]
    if ppopt_available():
        assert row.get("pp_regions") == row["regions"], row


def _check_online_eval(result: dict) -> None:
    rows = {r["method"]: r for r in result["rows"]}
    assert rows["law(σ)"]["failures"] == 0
    for method in ("daqp.solve", "daqp.Model", "piqp"):
        assert rows[method]["failures"] == 0
        assert rows[method]["max_diff"] <= 1e-4, (method, rows[method])
    summary = result["summary"]
    assert np.isfinite(summary["batch_points_per_s"]) and summary["batch_points_per_s"] > 0


def _check_point_qp(result: dict) -> None:
    summary = result["summary"]
    assert summary["feasibility_disagree"] == 0 and summary["worse_optimum"] == 0, summary
    for row in result["rows"]:
        assert row["optimal"] + row["infeasible"] + row["unsettled"] == summary["points_per_problem"], row


def _check_loop(result: dict) -> None:
    assert result["lockstep"] and result["realtime"]
    bus = result["bus_alone"]
    assert set(bus) == set(runnable(BUS_VARIANTS)), bus
    for name, row in bus.items():
        assert row["round_trips"] == BUS_ROUND_TRIPS[1], (name, row)
        assert row["round_trips_per_s"] > 0 and row["measurement_bytes"] > 0 and row["command_bytes"] > 0
        assert 0 < row["round_trip_p50_s"] <= row["round_trip_p99_s"], (name, row)
    rate = result["targets"]["lockstep_rate"]
    assert rate["bus_alone_best"] == max(row["round_trips_per_s"] for row in bus.values())
    assert result["controller_answer_s"] > 0 and 0 < rate["ceiling"] < rate["bus_alone_best"]


def _check_processes(result: dict) -> None:
    (row,) = result["rows"]
    assert row["same_partition_each_round"] == "yes", row
    assert row["regions_1"] == row["regions_2"] > 3000, row  # MPQP1 #1: no region near RADIUS_TOL
    assert row["seconds_1"] > 0 and row["seconds_2"] > 0


CHECKS = {"mpqp1": _check_mpqp1, "processes": _check_processes, "empsc": _check_empsc,
          "online_eval": _check_online_eval, "point_qp": _check_point_qp, "loop": _check_loop}


def test_processes_within_a_time_limit():
    """``bench_processes --limit``: solves stopped at the limit report the regions found by then."""
    from tests.benchmarks.bench_processes import main

    (row,) = main(quick=True, limit=0.3)["rows"]  # MPQP1 #1 takes ~1 s, 3510 regions
    assert row["finished_1"] == row["finished_2"] == "no", row
    assert 0 < row["regions_1"] < 3510 and 0 < row["regions_2"] < 3510, row
    assert row["regions_ratio_2_over_1"] == round(row["regions_2"] / row["regions_1"], 3)
    with pytest.raises(ValueError, match="--limit"):
        main(quick=True, limit=0.0)
