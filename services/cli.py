"""The `empc` command: one subcommand family per service, each registered by its own module."""

from __future__ import annotations

import argparse
import importlib
import sys

#: Modules that add subcommands; each defines ``register(subparsers) -> None`` and sets ``func``.
#: A module that runs a service also defines ``register_serve(serve_subparsers)``, which adds its parser
#: under the one shared ``empc serve`` command (``empc serve synthesis``, ``empc serve logger`` ...).
COMMAND_MODULES = (
    "services.solve_commands",
    "services.logger.commands",
    "services.synthesis.commands",
    "services.pmsm_commands",
    "services.emulator.commands",
    "services.runtime.commands",
    "services.logger.replay_commands",
    "services.demo",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="empc", description="Explicit MPC for power-electronic drives")
    subparsers = parser.add_subparsers(dest="command", required=True)
    serve = subparsers.add_parser("serve", help="run one of the services")
    serve_subparsers = serve.add_subparsers(dest="service", required=True)
    for module_name in COMMAND_MODULES:
        module = importlib.import_module(module_name)
        module.register(subparsers)
        if hasattr(module, "register_serve"):
            module.register_serve(serve_subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
