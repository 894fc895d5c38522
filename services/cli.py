"""The `empc` command: one subcommand family per service, each registered by its own module."""

from __future__ import annotations

import argparse
import importlib
import sys

#: Modules that add subcommands; each defines ``register(subparsers) -> None`` and sets ``func`` on its parsers.
COMMAND_MODULES = (
    "services.explicit.commands",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="empc", description="Explicit MPC for power-electronic drives")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
