"""``empc report``: metrics table and side-by-side plots of one or more recorded runs."""

from __future__ import annotations

import json
import pathlib
from collections.abc import Sequence

from .plots import plot_runs
from .runlog import read_run
from .summary import RunMetrics, json_safe, metrics_table, run_metrics, torque_orders_table


def _labels(paths: Sequence[pathlib.Path], metrics: list[RunMetrics]) -> list[str]:
    """Run labels from the config; the file name is added where two runs would read the same."""
    labels = [m.label for m in metrics]
    return [f"{label} ({p.name})" if labels.count(label) > 1 else label
            for label, p in zip(labels, paths, strict=True)]


def build_report(paths: Sequence[str | pathlib.Path], out: pathlib.Path, plots: bool = True,
                 drive: str | None = None) -> dict:
    """Read each MCAP run, compute its metrics, write report.md, metrics.json and the PNGs into ``out``.

    ``drive`` picks one drive's topics in a live session that recorded several (default: all).
    """
    paths = [pathlib.Path(p) for p in paths]
    logged = [read_run(p, drive) for p in paths]
    for run in logged:
        # a live session carries no run config; its commands name the controller (NAME@VERSION)
        run.result.config.setdefault("controller_name", run.controller_label)
    first = [run_metrics(run.result) for run in logged]
    labels = _labels(paths, first)
    runs = [run_metrics(run.result, label=label) for run, label in zip(logged, labels, strict=True)]
    out.mkdir(parents=True, exist_ok=True)
    files = plot_runs([(run.result, m) for run, m in zip(logged, runs, strict=True)], out) if plots else []
    oracle_lines = [
        f"- {m.label}: explicit vs online (piqp) over {m.oracle['periods']} periods, worst |Δ| = "
        f"{m.oracle['worst_abs_diff']:.3g} A ({'agree' if m.oracle['agree'] else 'DISAGREE'} to "
        f"{m.oracle['tolerance']:g})"
        for m in runs if m.oracle
    ]
    text = "\n\n".join(
        ["# Run report", metrics_table(runs),
         "SR is the peak-to-peak of the measured (FOAW) speed over the steady window; the true-speed "
         "ripple is beside it. TRF: pk-pk of the generated torque / 0.0955 Nm. THD: true phase-a current, "
         "orders 2-40.",
         "## Torque ripple at the PDOB's orders", torque_orders_table(runs)]
        + (["## Oracle", "\n".join(oracle_lines)] if oracle_lines else [])
        + ["## Plots", "\n".join(f"![{p.stem}]({p.name})" for p in files)]
    ) + "\n"
    (out / "report.md").write_text(text)
    data = {"runs": [json_safe(m.to_dict()) | {"file": str(p)} for m, p in zip(runs, paths, strict=True)],
            "plots": [str(p) for p in files]}
    (out / "metrics.json").write_text(json.dumps(data, indent=2))
    return {"metrics": runs, "plots": files, "markdown": text, "out": out}
