"""``empc serve logger`` and ``empc mcap recover|info``."""

from __future__ import annotations

import argparse
import json
import pathlib

from services.bus import add_zenoh_arguments, config_from_args
from services.logger._settings import DEFAULT_CHUNK_BYTES, DEFAULT_FLUSH_S
from services.logger.node import printer, run_logger, stop_on_signals
from services.logger.reader import McapSessionReader
from services.logger.recover import recover
from services.logger.writer import McapSessionWriter

_MB = 1 << 20
_KB = 1 << 10


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``mcap recover|info`` to ``empc``; ``serve logger`` comes from :func:`register_serve`."""
    mcap = subparsers.add_parser("mcap", help="inspect and repair MCAP session files")
    actions = mcap.add_subparsers(dest="mcap_command", required=True)
    repair = actions.add_parser("recover", help="rescue the complete chunks of a file whose writer died")
    repair.add_argument("broken", type=pathlib.Path)
    repair.add_argument("out", type=pathlib.Path)
    repair.set_defaults(func=_recover)
    info = actions.add_parser("info", help="topics, message counts and sequence gaps (JSON)")
    info.add_argument("files", type=pathlib.Path, nargs="+", help="one session, rotated files in order")
    info.set_defaults(func=_info)


def register_serve(serve_subparsers: argparse._SubParsersAction) -> None:
    """Add the ``logger`` choice to ``empc serve``."""
    parser = serve_subparsers.add_parser("logger", help="record every bus message (empc/**) to MCAP")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("session.mcap"),
                        help="MCAP file (with rotation: OUT-0000.mcap, OUT-0001.mcap, ...)")
    parser.add_argument("--rotate-mb", type=float, default=None, help="start a new file after this many MB")
    parser.add_argument("--rotate-s", type=float, default=None,
                        help="start a new file after this many seconds")
    parser.add_argument("--chunk-kb", type=float, default=DEFAULT_CHUNK_BYTES / _KB,
                        help="uncompressed chunk size: at most this much is lost on kill -9")
    parser.add_argument("--flush-s", type=float, default=DEFAULT_FLUSH_S,
                        help="write a partly filled chunk after this many seconds")
    add_zenoh_arguments(parser)
    parser.set_defaults(func=_serve_logger)


def _serve_logger(args: argparse.Namespace) -> int:
    writer = McapSessionWriter(
        args.out,
        rotate_bytes=None if args.rotate_mb is None else int(args.rotate_mb * _MB),
        rotate_s=args.rotate_s,
        chunk_bytes=int(args.chunk_kb * _KB),
        flush_s=args.flush_s,
    )
    run_logger(writer, config_from_args(args), stop_on_signals(), printer())
    return 0


def _recover(args: argparse.Namespace) -> int:
    report = recover(args.broken, args.out)
    print(f"{args.out}: {report}")
    return 0 if report.messages else 1


def _info(args: argparse.Namespace) -> int:
    reader = McapSessionReader(args.files)
    print(json.dumps({"topics": reader.topic_counts(), "sequence": reader.sequence_gaps()}, indent=2))
    return 0
