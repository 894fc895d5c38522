"""`empc solve`: compile a raw mp-QP (the fields of ``MPQP`` as JSON) into an explicit law, locally."""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from services.explicit import MPQP, ExplicitMPCError, SolverSettings, solve
from services.progress import ProgressBar

#: The JSON fields of an mp-QP file, in the order of ``MPQP``.
MPQP_FIELDS = ("H", "f", "F", "A", "b", "B", "theta_min", "theta_max", "A_theta", "b_theta")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("solve", help="solve an mp-QP (JSON with the MPQP fields) exactly")
    parser.add_argument("problem", type=pathlib.Path, help="JSON file with H, f, F, A, b, B, theta_min, ...")
    parser.add_argument("--outputs", type=int, nargs="+", help="indices of z the law applies")
    parser.add_argument("--max-regions", type=int, default=SolverSettings.max_regions)
    parser.add_argument("--time-limit", type=float, default=SolverSettings.time_limit, help="seconds")
    parser.add_argument("--processes", type=int, choices=(1, 2), default=SolverSettings.processes,
                        help="2: a second process builds regions ahead (the same partition on every run)")
    parser.add_argument("--law", type=pathlib.Path, help="write the law file (JSON) here")
    parser.add_argument("--export-c", type=pathlib.Path, metavar="DIR", help="write controller.c/.h here")
    parser.add_argument("--plot", type=pathlib.Path, metavar="PNG", help="partition plot over θ0, θ1")
    parser.set_defaults(func=run)


def load_problem(path: pathlib.Path) -> MPQP:
    """Read an mp-QP JSON file; unknown or missing fields are reported by name."""
    data = json.loads(path.read_text())
    unknown = sorted(set(data) - set(MPQP_FIELDS))
    if unknown:
        raise ValueError(f"{path}: unknown fields {unknown}; expected {list(MPQP_FIELDS)}")
    missing = [name for name in MPQP_FIELDS[:8] if name not in data]
    if missing:
        raise ValueError(f"{path}: missing fields {missing}")
    return MPQP(**{name: data[name] for name in MPQP_FIELDS if name in data})


def run(args: argparse.Namespace) -> int:
    try:
        problem = load_problem(args.problem)
    except (OSError, ValueError) as exc:
        print(f"empc solve: {exc}", file=sys.stderr)
        return 2
    bar = ProgressBar("exploring")
    settings = SolverSettings(max_regions=args.max_regions, time_limit=args.time_limit,
                              processes=args.processes)
    try:
        law = solve(problem, outputs=args.outputs, settings=settings,
                    progress=lambda found, queued: bar.update(found, note=f"regions, {queued} facets queued"))
    except ExplicitMPCError as exc:
        bar.close()
        print(f"empc solve: {exc}", file=sys.stderr)
        return 1
    bar.close(law.n_regions, note="regions")
    if args.law:
        args.law.write_text(json.dumps(law.to_dict()))
    if args.export_c:
        for path in law.export_c(args.export_c):
            print(f"wrote {path}")
    if args.plot:
        print(f"wrote {law.plot(args.plot)}")
    print(json.dumps(law.stats(), indent=2))
    return 0
