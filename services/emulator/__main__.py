"""``python -m services.emulator serve emulator pmsm ...``: the emulator without the rest of the CLI."""

from __future__ import annotations

import argparse
import sys

from services.emulator import commands


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.emulator")
    serve = parser.add_subparsers(dest="command", required=True).add_parser("serve")
    commands.register_serve(serve.add_subparsers(dest="service", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
