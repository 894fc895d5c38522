"""Run every benchmark of tests/benchmarks: ``make bench`` (``python -m tests.benchmarks.run_all``).

    .venv/bin/python -m tests.benchmarks.run_all [--quick] [--only mpqp1,empsc]

A benchmark is a module ``bench_<name>.py`` here whose ``main(quick: bool = False) -> dict`` prints a
table and returns its results. Modules whose ``main`` does not take ``quick`` are listed as not
following the convention and not run. Each benchmark's result, or its error, goes to
``out/bench/run_all.json`` (``out/bench/quick/`` with --quick); the exit code is non-zero when any
benchmark raised.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import pathlib
import sys
import time
import traceback
from collections.abc import Callable

from tests.benchmarks import OUT_DIR

HERE = pathlib.Path(__file__).resolve().parent


def benchmark_names() -> list[str]:
    """The ``<name>`` of every ``bench_<name>.py`` beside this file, sorted."""
    return sorted(p.stem[len("bench_"):] for p in HERE.glob("bench_*.py"))


def load(name: str) -> Callable[..., dict]:
    """``main`` of ``tests.benchmarks.bench_<name>``; TypeError if it does not follow the convention."""
    module = importlib.import_module(f"tests.benchmarks.bench_{name}")
    main = getattr(module, "main", None)
    if main is None:
        raise TypeError(f"bench_{name}.py has no main(quick: bool) -> dict")
    parameters = list(inspect.signature(main).parameters)
    if not parameters or parameters[0] != "quick":
        raise TypeError(f"bench_{name}.main{inspect.signature(main)} does not take `quick` first; "
                        f"the convention is main(quick: bool = False) -> dict")
    return main


def run(names: list[str], quick: bool) -> dict[str, dict]:
    report: dict[str, dict] = {}
    for name in names:
        print(f"\n=== bench_{name} ({'quick' if quick else 'full'}) ===", flush=True)
        start = time.perf_counter()
        try:
            main = load(name)
        except TypeError as exc:
            print(f"not run: {exc}", flush=True)
            report[name] = {"status": "not run", "reason": str(exc)}
            continue
        try:
            result = main(quick=quick)
            report[name] = {"status": "ok", "seconds": time.perf_counter() - start, "result": result}
        except Exception as exc:
            traceback.print_exc()
            report[name] = {"status": "error", "seconds": time.perf_counter() - start,
                            "error": f"{type(exc).__name__}: {exc}"}
    return report


def _strip(value: object) -> object:
    """Results without bulky arrays, for the JSON report."""
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strip(v) for v in value]
    if hasattr(value, "tolist") and getattr(value, "size", 0) > 50:
        return f"<array {getattr(value, 'shape', '')}>"
    return value


def cli(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes (what make test runs)")
    parser.add_argument("--only", type=str, default=None, help="comma-separated names, e.g. mpqp1,empsc")
    args = parser.parse_args(argv)
    names = benchmark_names() if not args.only else args.only.split(",")
    report = run(names, args.quick)
    out_dir = OUT_DIR / "quick" if args.quick else OUT_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "run_all.json").write_text(json.dumps(_strip(report), indent=1, default=str))
    print("\n=== summary ===")
    for name, entry in report.items():
        extra = entry.get("reason") or entry.get("error") or f"{entry['seconds']:.1f} s"
        print(f"  bench_{name}: {entry['status']} ({extra})")
    return 1 if any(e["status"] == "error" for e in report.values()) else 0


if __name__ == "__main__":
    sys.exit(cli())
