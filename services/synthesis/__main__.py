"""``python -m services.synthesis [--host --port --store --workers]``: the same as ``empc serve synthesis``.

Steps: read the settings (options over ``EMPC_*`` variables), build the app, serve it with uvicorn.
"""

from __future__ import annotations

import argparse
import sys

from .commands import add_serve_arguments


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.synthesis", description="the synthesis service")
    add_serve_arguments(parser)
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
