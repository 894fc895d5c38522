"""``empc serve runtime``, ``empc serve artefacts`` and ``empc runtime swap``."""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

import zenoh

from services.bus import LOOP_RX_THREADS, add_zenoh_arguments, config_from_args, open_session, validate_name
from services.runtime._settings import DEFAULT_SPEED_RPM, SWAP_TIMEOUT_S
from services.runtime.artefacts import ArtefactUnavailable, ControllerRef, load_artefact, serve_artefacts
from services.runtime.controller import RuntimeController, UnsupportedArtefact, build_controller
from services.runtime.node import RuntimeNode, RuntimeOptions, SpeedReference, swap_key
from services.runtime.process import (
    add_process_arguments,
    cpu_latency_request,
    printer,
    stop_on_signals,
    tune_process,
)
from services.synthesis._settings import DEFAULT_STORE

#: Environment variable holding the synthesis service's bearer token, when reads need one.
ENV_TOKEN = "EMPC_API_TOKEN"


def register(subparsers: argparse._SubParsersAction) -> None:
    """``empc runtime swap``: ask a running runtime to change controller version."""
    runtime = subparsers.add_parser("runtime", help="talk to a running runtime node")
    actions = runtime.add_subparsers(dest="runtime_command", required=True)
    swap = actions.add_parser("swap", help="hot-swap the controller of a drive's runtime (bumpless)")
    swap.add_argument("controller", help="NAME@VERSION to swap in")
    swap.add_argument("--drive", required=True, type=lambda v: validate_name(v))
    add_zenoh_arguments(swap)
    swap.set_defaults(func=_swap)


def register_serve(serve_subparsers: argparse._SubParsersAction) -> None:
    """``empc serve runtime`` and ``empc serve artefacts``."""
    parser = serve_subparsers.add_parser(
        "runtime", help="run a controller artefact against a drive over Zenoh"
    )
    parser.add_argument("--drive", required=True, type=lambda v: validate_name(v), help="drive id")
    parser.add_argument("--controller", required=True, help="NAME[@VERSION] (default version: latest)")
    source = parser.add_argument_group("artefact source (default: the store folder)")
    source.add_argument("--store", type=pathlib.Path, default=DEFAULT_STORE, help=f"default {DEFAULT_STORE}")
    source.add_argument("--server", default=None, help="synthesis service URL, e.g. http://127.0.0.1:8000")
    source.add_argument(
        "--from-zenoh", action="store_true", help="fetch from the queryable empc/artefacts/NAME/VERSION"
    )
    parser.add_argument(
        "--speed-rpm", type=float, default=DEFAULT_SPEED_RPM, help="speed reference, a step at t = 0 (rpm)"
    )
    tuning = parser.add_argument_group("loop options (see tests/benchmarks/bench_loop.py)")
    tuning.add_argument(
        "--handler",
        choices=("callback", "direct", "channel"),
        default="callback",
        help="measurements in a callback (direct: on Zenoh's receiving thread) or from a FIFO channel",
    )
    tuning.add_argument("--express", action="store_true", help="express (unbatched) command publisher")
    add_process_arguments(tuning)
    faults = parser.add_argument_group("fault injection (tests)")
    faults.add_argument(
        "--inject-loss", type=float, default=0.0, help="drop this fraction of the measurements on arrival"
    )
    faults.add_argument("--loss-seed", type=int, default=0)
    add_zenoh_arguments(parser, rx_threads=LOOP_RX_THREADS)
    parser.set_defaults(func=_serve_runtime)

    artefacts = serve_subparsers.add_parser(
        "artefacts", help="serve a store's artefacts on empc/artefacts/**"
    )
    artefacts.add_argument("--store", type=pathlib.Path, default=DEFAULT_STORE)
    add_zenoh_arguments(artefacts)
    artefacts.set_defaults(func=_serve_artefacts)


def _loader(args: argparse.Namespace, session: zenoh.Session):  # type: ignore[no-untyped-def]
    def load(ref: ControllerRef) -> RuntimeController:
        loaded = load_artefact(
            ref,
            store=args.store,
            server=args.server,
            token=os.environ.get(ENV_TOKEN),
            session=session if args.from_zenoh else None,
        )
        return build_controller(loaded)

    return load


def _serve_runtime(args: argparse.Namespace) -> int:
    report = printer()
    tune_process(args, report)
    stop = stop_on_signals()
    with cpu_latency_request(args, report) as request, open_session(config_from_args(args)) as session:
        load = _loader(args, session)
        try:
            controller = load(ControllerRef.parse(args.controller))
        except (ArtefactUnavailable, UnsupportedArtefact, ValueError) as error:
            print(f"runtime: refusing to start: {error}", file=sys.stderr, flush=True)
            return 2
        options = RuntimeOptions(
            handler=args.handler,
            express=args.express,
            inject_loss=args.inject_loss,
            loss_seed=args.loss_seed,
            cpu_latency_held=request.held,
        )
        node = RuntimeNode(
            session, args.drive, controller, SpeedReference(args.speed_rpm), load, options, report
        )
        node.run(stop)
    return 0


def _serve_artefacts(args: argparse.Namespace) -> int:
    stop = stop_on_signals()
    with open_session(config_from_args(args)) as session:
        queryable = serve_artefacts(session, args.store)
        printer()(f"artefacts: serving {args.store} on empc/artefacts/**")
        stop.wait()
        queryable.undeclare()
    return 0


def _swap(args: argparse.Namespace) -> int:
    with open_session(config_from_args(args)) as session:
        key = swap_key(args.drive)
        for reply in session.get(f"{key}?controller={args.controller}", timeout=SWAP_TIMEOUT_S):
            if reply.ok is None:
                print(reply.err.payload.to_string(), file=sys.stderr)
                return 1
            print(json.dumps(json.loads(reply.ok.payload.to_bytes()), indent=2))
            return 0
    print(f"no runtime answered on {key} within {SWAP_TIMEOUT_S:g} s", file=sys.stderr)
    return 1
