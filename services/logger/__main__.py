"""``python -m services.logger serve logger ...`` / ``mcap ...``: the logger's commands without the
rest of ``empc`` (the same parsers ``empc`` registers)."""

from __future__ import annotations

import argparse
import sys

from services.logger.commands import register, register_serve


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.logger")
    subparsers = parser.add_subparsers(dest="command", required=True)
    register(subparsers)
    serve = subparsers.add_parser("serve", help="run the logger")
    register_serve(serve.add_subparsers(dest="service", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
