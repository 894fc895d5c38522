"""``empc serve emulator pmsm --drive ID --mode lockstep|realtime``."""

from __future__ import annotations

import argparse

from services.bus import LOOP_RX_THREADS, add_zenoh_arguments, config_from_args, open_session, validate_name
from services.emulator._settings import LOCKSTEP_COMMAND_TIMEOUT_S, SAFE_AFTER_PERIODS, START_TIMEOUT_S
from services.emulator.node import NO_RUNTIME, EmulatorNode, EmulatorOptions
from services.plants import LoadProfile, PMSMDrive
from services.runtime.process import (
    add_process_arguments,
    cpu_latency_request,
    printer,
    stop_on_signals,
    tune_process,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """No top-level commands: the emulator only runs under ``empc serve``."""


def register_serve(serve_subparsers: argparse._SubParsersAction) -> None:
    """``empc serve emulator pmsm ...``."""
    emulator = serve_subparsers.add_parser("emulator", help="a plant emulator on the bus")
    plants = emulator.add_subparsers(dest="plant", required=True)
    pmsm = plants.add_parser("pmsm", help="paper A's PMSM drive (services.plants.PMSMDrive)")
    pmsm.add_argument("--drive", required=True, type=lambda v: validate_name(v), help="drive id")
    pmsm.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    pmsm.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated time (s), then exit (default: run until stopped)",
    )
    pmsm.add_argument("--seed", type=int, default=0, help="seed of the current-sensor noise")
    pmsm.add_argument("--load-nm", type=float, default=0.0, help="load torque T_L (Nm)")
    pmsm.add_argument("--load-from", type=float, default=None, help="load on from this time (s)")
    pmsm.add_argument("--load-to", type=float, default=None, help="load off from this time (s)")
    safety = pmsm.add_argument_group("safety")
    safety.add_argument(
        "--safe-after",
        type=int,
        default=SAFE_AFTER_PERIODS,
        help="periods without a command before the safe state (i_q_ref = 0)",
    )
    safety.add_argument(
        "--command-timeout",
        type=float,
        default=LOCKSTEP_COMMAND_TIMEOUT_S,
        help="lockstep: wall-clock wait for a period's command (s)",
    )
    safety.add_argument(
        "--start-timeout",
        type=float,
        default=START_TIMEOUT_S,
        help="wait this long for the runtime at start (s)",
    )
    tuning = pmsm.add_argument_group("loop options (see tests/benchmarks/bench_loop.py)")
    tuning.add_argument("--express", action="store_true", help="express (unbatched) measurement publisher")
    tuning.add_argument(
        "--busy-wait", action="store_true", help="realtime: spin to each tick instead of sleeping"
    )
    tuning.add_argument(
        "--handler",
        choices=("callback", "direct", "channel"),
        default="callback",
        help="commands in a callback (direct: on Zenoh's receiving thread) or from a polled FIFO channel",
    )
    tuning.add_argument("--no-truth", action="store_true", help="do not publish the truth channel")
    add_process_arguments(tuning)
    add_zenoh_arguments(pmsm, rx_threads=LOOP_RX_THREADS)
    pmsm.set_defaults(func=_serve_pmsm)


def _serve_pmsm(args: argparse.Namespace) -> int:
    report = printer()
    tune_process(args, report)
    stop = stop_on_signals()
    drive = PMSMDrive(seed=args.seed, load=LoadProfile(args.load_nm, args.load_from, args.load_to))
    options = EmulatorOptions(
        mode=args.mode,
        duration=args.duration,
        safe_after=args.safe_after,
        command_timeout=args.command_timeout,
        start_timeout=args.start_timeout,
        express=args.express,
        busy_wait=args.busy_wait,
        truth=not args.no_truth,
        handler=args.handler,
    )
    with cpu_latency_request(args, report) as request, open_session(config_from_args(args)) as session:
        options.cpu_latency_held = request.held
        summary = EmulatorNode(session, args.drive, drive, options, report).run(stop)
    return 1 if summary["reason"] == NO_RUNTIME else 0
