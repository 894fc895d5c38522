"""``empc simulate pmsm``, ``empc report`` and ``empc bench pmsm``: paper A offline (issue 3).

rpm at this boundary only; everything passed on is SI (the runner converts speed_rpm itself).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from services.progress import ProgressBar

#: Default output folders (under the current directory).
DEFAULT_REPORT_DIR = pathlib.Path("out/report")
DEFAULT_BENCH_DIR = pathlib.Path("out/bench")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``simulate pmsm``, ``report`` and ``bench pmsm`` to ``empc``."""
    from services.control.scenarios import CONTROLLERS

    simulate = subparsers.add_parser("simulate", help="run a plant and controller offline, write MCAP")
    plants = simulate.add_subparsers(dest="plant", required=True)
    pmsm = plants.add_parser("pmsm", help="paper A's PMSM drive: speed step from standstill at t = 0")
    pmsm.add_argument("--controller", choices=CONTROLLERS, default="empsc")
    pmsm.add_argument("--speed", type=float, required=True, help="speed reference after the step (rpm)")
    pmsm.add_argument("--duration", type=float, required=True, help="simulated time (s)")
    pmsm.add_argument("--load", type=float, default=0.0, help="load torque T_L (Nm)")
    pmsm.add_argument("--load-from", type=float, default=None, help="load on at (s); default t = 0")
    pmsm.add_argument("--load-to", type=float, default=None, help="load off at (s); default the end")
    pmsm.add_argument("--seed", type=int, default=None, help="drive noise seed (default: the bench's)")
    pmsm.add_argument("--check-online", action="store_true",
                      help="empsc: solve every period with piqp too and report the worst difference")
    pmsm.add_argument("--out", type=pathlib.Path, required=True, help="MCAP file to write")
    pmsm.set_defaults(func=_simulate)

    report = subparsers.add_parser("report", help="metrics table and plots of MCAP runs, side by side")
    report.add_argument("runs", type=pathlib.Path, nargs="+", help="MCAP files (one run each)")
    report.add_argument("--out", type=pathlib.Path, default=DEFAULT_REPORT_DIR,
                        help="folder for report.md, metrics.json and the PNGs")
    report.add_argument("--no-plots", action="store_true", help="the tables only")
    report.add_argument("--drive", default=None,
                        help="drive id in a live session with several drives (default: all topics)")
    report.set_defaults(func=_report)

    bench = subparsers.add_parser("bench", help="reproduce a paper's results")
    benches = bench.add_subparsers(dest="bench", required=True)
    bench_pmsm = benches.add_parser(
        "pmsm", help="paper A: Table 5, step test, load test, ours beside the paper's")
    bench_pmsm.add_argument("--quick", action="store_true", help="1 controller × 1 speed, short run (smoke)")
    bench_pmsm.add_argument("--workers", type=int, default=None, help="processes (default 2)")
    bench_pmsm.add_argument("--out", type=pathlib.Path, default=DEFAULT_BENCH_DIR,
                            help="folder for table5.md and bench.json")
    bench_pmsm.set_defaults(func=_bench)


def _simulate(args: argparse.Namespace) -> int:
    from services.control.scenarios import DRIVE_SEED, EXPLICIT_CONTROLLERS, make_controller
    from services.control.simulation import run_scenario
    from services.plants import PMSMDrive
    from services.reports.runlog import write_run

    if args.check_online and args.controller not in EXPLICIT_CONTROLLERS:
        print(f"--check-online applies to --controller {' or '.join(EXPLICIT_CONTROLLERS)} only "
              "(the others have no explicit law)", file=sys.stderr)
        return 2
    built = make_controller(args.controller, check_online=args.check_online,
                            report=lambda text: print(text, file=sys.stderr))
    drive = PMSMDrive(seed=DRIVE_SEED if args.seed is None else args.seed)
    bar = ProgressBar(f"simulate {args.controller} {args.speed:g} rpm")
    result = run_scenario(built.controller, drive, args.speed, args.duration, args.load, args.load_from,
                          args.load_to, progress=lambda done, total: bar.update(done, total, "periods"))
    bar.close(len(result.t), "periods")
    config = dict(result.config)
    config.update(controller_name=built.name, controller_label=built.label, law_origin=built.law_origin)
    if built.oracle is not None:
        config["oracle"] = built.oracle.summary()
    writing = ProgressBar(f"write {args.out}")
    write_run(args.out, result, built.label, config,
              progress=lambda done, total: writing.update(done, total, "periods"))
    writing.close(len(result.t), "periods")
    print(f"wrote {args.out}: {len(result.t)} speed periods, {len(result.truth_t)} current steps, "
          f"controller {built.label}" + (f" ({built.law_origin})" if built.law_origin else ""))
    if built.oracle is not None:
        o = config["oracle"]
        verdict = "agree" if o["agree"] else "DISAGREE"
        print(f"oracle: explicit vs piqp over {o['periods']} periods: "
              f"worst |Δ| = {o['worst_abs_diff']:.3g} A "
              f"({verdict} to {o['tolerance']:g}; piqp failures {o['online_failures']})")
        if not o["agree"]:
            return 1
    return 0


def _report(args: argparse.Namespace) -> int:
    from services.reports.report import build_report

    done = build_report(args.runs, args.out, plots=not args.no_plots, drive=args.drive)
    print(done["markdown"])
    print(f"wrote {args.out / 'report.md'}, {args.out / 'metrics.json'}"
          + "".join(f", {p}" for p in done["plots"]))
    return 0


def _bench(args: argparse.Namespace) -> int:
    from services.reports.bench import DEFAULT_WORKERS, run_bench

    outcome = run_bench(quick=args.quick, workers=args.workers or DEFAULT_WORKERS, out=args.out)
    print(json.dumps({"wrote": [str(p) for p in outcome["files"]], "failed_runs": len(outcome["failures"])}))
    return 1 if outcome["failures"] else 0
