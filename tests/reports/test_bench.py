"""The bench's tables: changes against PI, verdicts against the targets, the quick run end to end."""

from __future__ import annotations

import pathlib

import pytest

from services.reports import bench
from services.reports.bench import TARGETS, change, improvement_table, load_table, run_bench, step_table


def _metrics(**values: float) -> dict:
    base = {"SR": 10.0, "SR_true": 1.0, "TRF": 40.0, "THD": 20.0, "overshoot": 5.0, "overshoot_true": 3.0,
            "settling": 0.3, "load_dip": 30.0, "load_dip_true": 29.0, "load_recovery": 0.1,
            "torque_orders": {}}
    return base | values


def test_change_is_relative_in_percent() -> None:
    assert change(20.0, 40.0) == pytest.approx(-50.0)
    assert change(50.0, 40.0) == pytest.approx(25.0)
    assert change(1.0, 0.0) is None and change(float("inf"), 1.0) is None


def test_improvement_verdicts_follow_the_targets() -> None:
    results = {("table5", "pi", 2000.0): _metrics(),
               ("table5", "empsc", 2000.0): _metrics(TRF=20.0, THD=16.0)}   # −50 % TRF, −20 % THD
    row = next(line for line in improvement_table(results).splitlines() if line.startswith("| empsc"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[4] == "-50 %" and cells[6] == "met"
    assert cells[7] == "-20 %" and cells[9] == f"MISSED (-20 % vs {TARGETS['THD']:+.0f} %)"
    # the paper's own change at 2000 rpm, from its Table 5 columns (22.9 vs 37.5)
    assert cells[5] == f"{(22.9 / 37.5 - 1) * 100:+.0f} %"


def test_step_and_load_verdicts() -> None:
    results = {("table5", "pi", 2000.0): _metrics(), ("table5", "empsc", 2000.0): _metrics(
        overshoot_true=0.2, settling=0.2), ("load", "pi", 2000.0): _metrics(),
        ("load", "empsc", 2000.0): _metrics(load_dip=20.0)}
    step = next(line for line in step_table(results).splitlines() if line.startswith("| empsc"))
    assert "| met | met |" in step
    pi_step = next(line for line in step_table(results).splitlines() if line.startswith("| pi"))
    assert "MISSED (3 rpm)" in pi_step
    load = next(line for line in load_table(results).splitlines() if line.startswith("| empsc"))
    assert "-33 %" in load and "MISSED" in load


def test_quick_bench_runs_and_writes_its_tables(tmp_path: pathlib.Path) -> None:
    outcome = run_bench(quick=True, workers=1, out=tmp_path)
    (key, metrics), = outcome["results"].items()
    assert key == ("table5", bench.QUICK_CONTROLLERS[0], bench.QUICK_SCENARIO.speed_rpm)
    assert metrics["SR"] > 0 and metrics["TRF"] > 0 and metrics["THD"] > 0
    text = (tmp_path / "table5-quick.md").read_text()
    assert f"| SR (rpm pk-pk) | {bench.QUICK_SCENARIO.speed_rpm:g} |" in text and "paper PI" in text


def test_limits_tell_the_drive_from_a_limit_cycle() -> None:
    i_q_max = bench.PAPER_A.i_q_max
    results = {
        # one-sided: full current asked, 2.3 A obtained, speed 25 % short -> the drive's voltage limit
        ("table5", "pi", 3000.0): _metrics(speed_mean=2240.0, clamped=100.0, i_q_mean=2.3,
                                           i_q_ref_mean=i_q_max),
        # both limits half of the time, mean near 0, on speed -> the controller's own limit cycle
        ("table5", "empsc", 300.0): _metrics(speed_mean=300.0, clamped=60.0, i_q_mean=0.3, i_q_ref_mean=0.3),
        ("table5", "pi", 300.0): _metrics(speed_mean=300.0, clamped=0.0, i_q_mean=0.3, i_q_ref_mean=0.3),
    }
    lines = bench.limit_lines(results)
    assert len(lines) == 2
    drive = next(line for line in lines if "3000 rpm" in line)
    assert "run out of voltage" in drive and "steady speed 2240 rpm" in drive and "2.30 A" in drive
    cycle = next(line for line in lines if "300 rpm" in line)
    assert "(empsc)" in cycle and "limit cycle" in cycle and "PI holds the same speed" in cycle


def test_step_notes_name_the_runs_the_current_limit_settles() -> None:
    results = {("table5", "pi", 2000.0): _metrics(settling=0.2165, full_current_s=0.223),
               ("table5", "empsc", 2000.0): _metrics(settling=0.30, full_current_s=0.10)}
    (note,) = bench.step_notes(results)
    assert note.startswith("pi:") and "0.216 s" in note and "0.223 s" in note


def test_a_failing_run_is_reported_and_the_rest_go_on(tmp_path: pathlib.Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    jobs = [bench.Job("table5", "no-such-controller", bench.QUICK_SCENARIO),
            bench.Job("table5", "pi", bench.QUICK_SCENARIO)]
    monkeypatch.setattr(bench, "jobs_for", lambda quick: jobs)
    outcome = run_bench(quick=True, workers=1, out=tmp_path)
    assert list(outcome["results"]) == [("table5", "pi", bench.QUICK_SCENARIO.speed_rpm)]
    (failure,) = outcome["failures"]
    assert "no-such-controller" in failure and "ValueError" in failure
    assert "Runs that failed" in (tmp_path / "table5-quick.md").read_text()
