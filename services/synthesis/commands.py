"""The synthesis commands of ``empc``: ``compile``, ``artefacts list|show|verify|rebuild``, ``serve``."""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import tempfile
import time
from typing import Any

from services.progress import ProgressBar

from ._settings import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_STORE, ENV_TOKEN, ServiceSettings

#: Seconds between two polls of a job by ``empc compile --server``.
POLL_SECONDS = 0.25
#: Timeout of each HTTP request of the CLI (s).
HTTP_TIMEOUT = 30.0


# ------------------------------------------------------------------------ registration
def register(subparsers: argparse._SubParsersAction) -> None:
    compile_parser = subparsers.add_parser("compile", help="compile a controller spec into an artefact")
    compile_parser.add_argument("spec", type=pathlib.Path, help='JSON file: {"name", "kind", "spec"}')
    compile_parser.add_argument("--server", help="synthesis service URL (default: compile locally)")
    compile_parser.add_argument(
        "--store",
        type=pathlib.Path,
        default=None,
        help=f"store for a local compile (default {DEFAULT_STORE})",
    )
    compile_parser.add_argument(
        "--timeout", type=float, default=3600.0, help="give up waiting after S seconds"
    )
    compile_parser.set_defaults(func=_compile)

    artefacts = subparsers.add_parser("artefacts", help="browse and verify the artefact store")
    sub = artefacts.add_subparsers(dest="artefacts_command", required=True)
    listing = sub.add_parser("list", help="controllers and their versions")
    show = sub.add_parser("show", help="a version's manifest (or one of its files)")
    show.add_argument("name")
    show.add_argument("version", nargs="?", default="latest")
    show.add_argument("--file", help="print this file of the version instead of the manifest")
    verify = sub.add_parser("verify", help="check every hash (all versions, one controller, or one version)")
    verify.add_argument("name", nargs="?")
    verify.add_argument("version", nargs="?")
    rebuild = sub.add_parser("rebuild", help="compile the shipped seed controllers into the store")
    rebuild.add_argument(
        "--check",
        action="store_true",
        help="compile into a scratch store and compare with the stored versions",
    )
    for parser in (listing, show, verify, rebuild):
        parser.add_argument("--store", type=pathlib.Path, default=None, help=f"default {DEFAULT_STORE}")
    listing.set_defaults(func=_list)
    show.set_defaults(func=_show)
    verify.set_defaults(func=_verify)
    rebuild.set_defaults(func=_rebuild)


def register_serve(serve_subparsers: argparse._SubParsersAction) -> None:
    add_serve_arguments(serve_subparsers.add_parser("synthesis", help="the synthesis HTTP service"))


def add_serve_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``empc serve synthesis`` (also ``python -m services.synthesis``)."""
    parser.add_argument("--host", default=DEFAULT_HOST)
    parser.add_argument("--port", type=int, default=DEFAULT_PORT)
    parser.add_argument(
        "--store", type=pathlib.Path, default=None, help=f"default $EMPC_STORE or {DEFAULT_STORE}"
    )
    parser.add_argument("--workers", type=int, default=None, help="compile processes")
    parser.set_defaults(func=_serve)


# ------------------------------------------------------------------------ helpers
def _store(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from .store import ArtefactStore

    return ArtefactStore(args.store or ServiceSettings.from_env().store)


class _Bar:
    """The shared progress line (services.progress), fed with the regions found so far."""

    def __init__(self, label: str) -> None:
        self._bar = ProgressBar(f"compiling {label}")
        self._regions = 0

    def update(self, regions: int, state: str = "running") -> None:
        self._regions = regions
        self._bar.update(regions, note=f"regions ({state})")

    def close(self, state: str) -> None:
        self._bar.close(self._regions, note=f"regions ({state})")


def _print_json(value: Any) -> None:
    print(json.dumps(value, indent=2, sort_keys=True))


# ------------------------------------------------------------------------ commands
def _compile(args: argparse.Namespace) -> int:
    try:
        request = json.loads(args.spec.read_text())
    except (OSError, ValueError) as exc:
        print(f"empc compile: cannot read {args.spec}: {exc}", file=sys.stderr)
        return 2
    if not isinstance(request, dict):
        print(f"empc compile: {args.spec} must hold a JSON object {{name, kind, spec}}", file=sys.stderr)
        return 2
    if args.server:
        return _compile_remote(args, request)
    return _compile_local(args, request)


def _compile_local(args: argparse.Namespace, request: dict[str, Any]) -> int:
    from ._settings import VALIDATION_SAMPLES
    from .pipeline import CompileFailure, SpecError, compile_artefact, compiler_fingerprint, prepare

    store = _store(args)
    try:
        prepared = prepare(request.get("name"), request.get("kind"), request.get("spec"))
    except SpecError as exc:
        for error in exc.errors:
            print(f"empc compile: {'.'.join(map(str, error['loc']))}: {error['msg']}", file=sys.stderr)
        return 2
    existing = store.find(
        prepared.name, spec_sha256=prepared.spec_sha256, compiler_sha256=compiler_fingerprint()
    )
    if existing is not None:
        print(f"{prepared.name} version {existing} already holds this spec", file=sys.stderr)
        _print_json(store.manifest(prepared.name, existing))
        return 0
    bar = _Bar(prepared.name)
    try:
        manifest, files = compile_artefact(
            prepared.name,
            prepared.kind.name,
            prepared.spec_json,
            validation_samples=VALIDATION_SAMPLES,
            progress=bar.update,
        )
    except CompileFailure as exc:
        bar.close("failed")
        print(f"empc compile: {exc}", file=sys.stderr)
        return 1
    bar.update(manifest["n_regions"])
    bar.close("succeeded")
    version, _created = store.write(prepared.name, manifest, files)
    _print_json(store.manifest(prepared.name, version))
    return 0


def _compile_remote(args: argparse.Namespace, request: dict[str, Any]) -> int:
    import httpx

    headers = {"Authorization": f"Bearer {os.environ[ENV_TOKEN]}"} if os.environ.get(ENV_TOKEN) else {}
    with httpx.Client(base_url=args.server, headers=headers, timeout=HTTP_TIMEOUT) as client:
        reply = client.post("/v1/controllers", json=request)
        if reply.status_code != 202:
            print(f"empc compile: the server answered {reply.status_code}: {reply.text}", file=sys.stderr)
            return 2 if reply.status_code in (401, 413, 422) else 1
        location = reply.headers["Location"]
        bar = _Bar(str(request.get("name")))
        deadline = time.monotonic() + args.timeout
        job = reply.json()
        while job["state"] not in ("succeeded", "failed"):
            if time.monotonic() > deadline:
                bar.close(job["state"])
                print(
                    f"empc compile: gave up after {args.timeout:g} s; the job is {location}", file=sys.stderr
                )
                return 1
            bar.update(job["progress"], job["state"])
            time.sleep(POLL_SECONDS)
            job = client.get(location).json()
        bar.update(job["progress"], job["state"])
        bar.close(job["state"])
        if job["state"] == "failed":
            print(f"empc compile: {job['error']}", file=sys.stderr)
            return 1
        manifest = client.get(job["links"]["artefact"])
        manifest.raise_for_status()
        _print_json(manifest.json())
    return 0


def _list(args: argparse.Namespace) -> int:
    store = _store(args)
    for name in store.names():
        versions = store.versions(name)
        print(f"{name}\tversions {', '.join(map(str, versions))}\tlatest {versions[-1]}")
    return 0


def _show(args: argparse.Namespace) -> int:
    from .store import StoreError

    store = _store(args)
    try:
        if args.file:
            sys.stdout.write(store.read_file(args.name, args.version, args.file).decode())
        else:
            _print_json(store.manifest(args.name, args.version))
    except StoreError as exc:
        print(f"empc artefacts show: {exc}", file=sys.stderr)
        return 1
    return 0


def _verify(args: argparse.Namespace) -> int:
    from .store import StoreError

    store = _store(args)
    if args.name is None:
        report = store.verify_all()
    else:
        try:
            versions = [store.resolve(args.name, args.version)] if args.version else store.versions(args.name)
        except StoreError as exc:
            print(f"empc artefacts verify: {exc}", file=sys.stderr)
            return 1
        report = {args.name: {}}
        for version in versions:
            try:
                store.load(args.name, version)
                report[args.name][version] = None
            except StoreError as exc:
                report[args.name][version] = str(exc)
    bad = 0
    for name, versions in report.items():
        for version, error in versions.items():
            print(f"{name}/{version}: {'ok' if error is None else 'REFUSED: ' + error}")
            bad += error is not None
    return 1 if bad else 0


def _rebuild(args: argparse.Namespace) -> int:
    from .rebuild import check_seeds, rebuild_seeds

    store = _store(args)
    if args.check:
        with tempfile.TemporaryDirectory(prefix="empc-rebuild-") as scratch:
            problems = check_seeds(store, pathlib.Path(scratch))
        for problem in problems:
            print(problem, file=sys.stderr)
        print("shipped artefacts are reproduced byte for byte" if not problems else "MISMATCH")
        return 1 if problems else 0
    for name, version, created in rebuild_seeds(store):
        print(f"{name}/{version}: {'written' if created else 'unchanged (same content already stored)'}")
    return 0


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from .app import create_app

    settings = ServiceSettings.from_env(store=args.store, workers=args.workers)
    print(f"synthesis service on http://{args.host}:{args.port}, store {settings.store}", file=sys.stderr)
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="warning", access_log=False)
    return 0
