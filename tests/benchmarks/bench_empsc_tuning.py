"""How the EMPSC's input weight R trades torque ripple against load rejection, beside the PI (issue 3).

    .venv/bin/python -m tests.benchmarks.bench_empsc_tuning            # R sweep, 2000 rpm
    .venv/bin/python -m tests.benchmarks.bench_empsc_tuning --quick    # two weights, short runs

Paper A's weights Q = I, R = 0.01 I carry no units. In SI (rad/s, A) R = 0.01 makes the MPC's speed
gain 6.5 A·s/rad, 1.5 times the PI's K_p, and the loop amplifies the encoder's quantisation noise
through the FOAW estimate. This sweep is the evidence behind the tuned controller
(``services.control.params.TUNED_EMPSC``): for each R it runs the EMPSC (the QP solved online by
piqp, which equals the explicit law to 1e-6, see test_agreement_np8) on the frozen drive at
2000 rpm, the calibration point, and reports

- the steady state: TRF, THD, measured (and true) SR, overshoot of the step from standstill;
- the load test: 0.1 Nm on at LOAD_ON, the measured speed dip.

A second table keeps R at the tuned value and compares the PDOB's orders (paper A's 2, 6, 12; with
the 1st added; the tuned 1, 2) at 300 and 2000 rpm. The PI runs in the same sweep as the anchor;
each row shows its change against the PI in %. Writes ``out/bench/empsc_tuning.{csv,md,json}``,
``empsc_orders.{csv,md}`` and a PNG of TRF against the dip.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor

from tests.benchmarks import OUT_DIR, write_table

SPEED_RPM = 2000.0
#: Input weights swept (full, quick).
WEIGHTS = ((0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0), (0.01, 0.2))
#: Steady run (s); the metrics window is its second half. Load run: on at LOAD_ON until its end.
STEADY_S = (2.0, 0.8)
LOAD_ON = (1.0, 0.4)
LOAD_S = (1.6, 0.7)
LOAD_NM = 0.1
#: PDOB orders compared at the tuned R, and the speeds (rpm) they are compared at (full, quick).
ORDER_SETS = ((2, 6, 12), (1, 2, 6, 12), (1, 2))
ORDER_SPEEDS = ((300.0, 2000.0), ())
COLUMNS = ("controller", "r_weight", "TRF", "TRF_vs_pi", "THD", "THD_vs_pi", "SR", "SR_true",
           "overshoot_true", "load_dip", "dip_vs_pi")
ORDER_COLUMNS = ("rpm", "harmonics", "TRF", "TRF_vs_pi", "THD", "SR")


def _orders_run(job: tuple[float, tuple[int, ...] | None]) -> dict:
    """A steady run at ``rpm`` of the tuned EMPSC with these PDOB orders (None: the PI)."""
    from services.control.mpc import OnlineMPCController
    from services.control.params import TUNED_EMPSC
    from services.control.pi import PISpeedController
    from services.control.scenarios import DRIVE_SEED, STEADY_DURATION
    from services.control.simulation import run_scenario
    from services.plants import PMSMDrive
    from services.reports.summary import run_metrics

    rpm, harmonics = job
    controller = (PISpeedController(TUNED_EMPSC) if harmonics is None
                  else OnlineMPCController(dataclasses.replace(TUNED_EMPSC, harmonics=harmonics)))
    m = run_metrics(run_scenario(controller, PMSMDrive(seed=DRIVE_SEED), rpm, STEADY_DURATION))
    return {"rpm": rpm, "harmonics": "PI" if harmonics is None else ",".join(map(str, harmonics)),
            "TRF": m.TRF, "THD": m.THD, "SR": m.SR}


def _run(job: tuple[str, float | None, bool]) -> dict:
    """One controller (pi, or empsc with this R) through the steady and the load run."""
    from services.control.mpc import OnlineMPCController
    from services.control.params import TUNED_EMPSC
    from services.control.pi import PISpeedController
    from services.control.scenarios import DRIVE_SEED
    from services.control.simulation import run_scenario
    from services.plants import PMSMDrive
    from services.reports.summary import run_metrics

    name, r_weight, quick = job
    i = 1 if quick else 0

    def build():
        if name == "pi":
            return PISpeedController(TUNED_EMPSC)
        return OnlineMPCController(dataclasses.replace(TUNED_EMPSC, r_weight=r_weight))

    steady = run_metrics(run_scenario(build(), PMSMDrive(seed=DRIVE_SEED), SPEED_RPM, STEADY_S[i]))
    load = run_metrics(run_scenario(build(), PMSMDrive(seed=DRIVE_SEED), SPEED_RPM, LOAD_S[i],
                                    LOAD_NM, LOAD_ON[i], None))
    return {"controller": name, "r_weight": r_weight, "TRF": steady.TRF, "THD": steady.THD,
            "SR": steady.SR, "SR_true": steady.SR_true, "overshoot_true": steady.overshoot_true,
            "load_dip": load.load_dip}


def _plot(rows: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    mpc = [r for r in rows if r["controller"] == "empsc"]
    ax.plot([r["load_dip"] for r in mpc], [r["TRF"] for r in mpc], "o-", label="EMPSC, R swept")
    for r in mpc:
        ax.annotate(f"R={r['r_weight']:g}", (r["load_dip"], r["TRF"]), textcoords="offset points",
                    xytext=(4, 4), fontsize=8)
    for r in rows:
        if r["controller"] == "pi":
            ax.plot(r["load_dip"], r["TRF"], "s", color="black", label="PI (125 Hz)")
    ax.set_xlabel(f"speed dip under {LOAD_NM} Nm (rpm, measured)")
    ax.set_ylabel("TRF (% of rated torque)")
    ax.set_yscale("log")
    ax.set_title(f"EMPSC input weight at {SPEED_RPM:g} rpm: ripple against load rejection")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(quick: bool = False) -> dict:
    """Run the sweep (PI first, as the anchor), print and write the table; returns its rows."""
    i = 1 if quick else 0
    jobs = [("pi", None, quick)] + [("empsc", r, quick) for r in WEIGHTS[i]]
    order_jobs = [(v, h) for v in ORDER_SPEEDS[i] for h in (None, *ORDER_SETS)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        rows = list(pool.map(_run, jobs))
        order_rows = list(pool.map(_orders_run, order_jobs))
    pi = rows[0]
    for row in rows:
        for key, base in (("TRF", "TRF"), ("THD", "THD"), ("dip", "load_dip")):
            column = f"{key}_vs_pi"
            value = row["load_dip"] if key == "dip" else row[base]
            row[column] = 100.0 * (value / pi[base] - 1.0)
    notes = [f"{SPEED_RPM:g} rpm on the frozen drive; *_vs_pi: change against the PI in the same run (%)."]
    out = None if quick else OUT_DIR
    write_table("empsc_tuning", COLUMNS, rows, notes, out_dir=out)
    for row in order_rows:
        pi_row = next(r for r in order_rows if r["rpm"] == row["rpm"] and r["harmonics"] == "PI")
        row["TRF_vs_pi"] = 100.0 * (row["TRF"] / pi_row["TRF"] - 1.0)
    if order_rows:
        write_table("empsc_orders", ORDER_COLUMNS, order_rows,
                    ["PDOB orders at the tuned R, steady runs; TRF_vs_pi: change against the PI (%)."],
                    out_dir=out)
    if out is not None:
        (out / "empsc_tuning.json").write_text(json.dumps({"weights": rows, "orders": order_rows}, indent=1))
        _plot(rows, out / "empsc_tuning.png")
    return {"rows": rows, "orders": order_rows}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two weights, short runs")
    main(quick=parser.parse_args().quick)
