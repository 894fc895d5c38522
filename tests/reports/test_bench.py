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
