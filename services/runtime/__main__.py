"""``python -m services.runtime serve runtime ...``: the runtime without the rest of the CLI (quick start)."""

from __future__ import annotations

import argparse
import sys

from services.runtime import commands


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.runtime")
    subparsers = parser.add_subparsers(dest="command", required=True)
    commands.register(subparsers)
    serve = subparsers.add_parser("serve").add_subparsers(dest="service", required=True)
    commands.register_serve(serve)
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
