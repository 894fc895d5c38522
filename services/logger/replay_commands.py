"""``empc replay session.mcap [--controller NAME@VERSION] [--publish]``.

The controller is built from its artefact exactly as the runtime builds it
(services.runtime.controller), then handed to services.logger.replay: ``rerun`` compares its commands
with the logged ones, ``publish`` puts the session back on Zenoh at its original timing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys

from services.bus import add_zenoh_arguments, config_from_args, open_session
from services.progress import ProgressBar
from services.runtime.artefacts import ArtefactUnavailable, ControllerRef, load_from_store
from services.runtime.controller import UnsupportedArtefact, build_controller
from services.synthesis._settings import DEFAULT_STORE


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "replay", help="re-run a controller over a logged session, or re-publish it"
    )
    parser.add_argument("files", type=pathlib.Path, nargs="+", help="the session (rotated files in order)")
    parser.add_argument(
        "--controller", default=None, help="NAME@VERSION to re-run (default: the one in the logged commands)"
    )
    parser.add_argument("--drive", default=None, help="drive to replay (default: the only one)")
    parser.add_argument("--store", type=pathlib.Path, default=DEFAULT_STORE, help=f"default {DEFAULT_STORE}")
    parser.add_argument(
        "--publish", action="store_true", help="put the session back on Zenoh at its original timing instead"
    )
    parser.add_argument("--speed", type=float, default=1.0, help="with --publish: this many times as fast")
    parser.add_argument("--json", action="store_true", help="print the comparison as JSON")
    add_zenoh_arguments(parser)
    parser.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    # Imported here: every `empc` command imports this module to build its parser.
    from services.logger.replay import load_sessions, logged_controller, one_drive, publish, replay

    files = [str(f) for f in args.files]
    if args.publish:
        bar = ProgressBar("replay --publish")
        with open_session(config_from_args(args)) as session:
            sent = publish(files, session, args.speed, bar)
        bar.close(sent, note="messages")
        print(f"published {sent} messages from {', '.join(files)}")
        return 0
    try:
        drive = one_drive(load_sessions(files), args.drive)
        name = args.controller or logged_controller(drive)
        runtime = build_controller(load_from_store(args.store, ControllerRef.parse(name)))
    except (LookupError, ArtefactUnavailable, UnsupportedArtefact) as error:
        print(f"replay: {error}", file=sys.stderr)
        return 2
    bar = ProgressBar(f"replay {runtime.label} on drive {drive.drive}")
    report = replay(drive, runtime, lambda done, total: bar.update(done, total))
    bar.close(report.compared, note="periods compared")
    print(json.dumps(dataclasses.asdict(report), indent=2) if args.json else "\n".join(report.lines()))
    return 0
