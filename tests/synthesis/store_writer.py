"""A child process that writes versions into a store (see main); run by the store tests.

    python -m tests.synthesis.store_writer ROOT NAME COUNT SIZE TAG

Each version has distinct content (the tag and its index), files of SIZE bytes; it prints one line per
version it stored, ``<index> <version>``.  The store tests run two at once, or kill one with SIGKILL.
"""

from __future__ import annotations

import sys

from services.synthesis.artefact import make_manifest
from services.synthesis.store import ArtefactStore


def artefact(name: str, tag: str, index: int, size: int) -> tuple[dict, dict[str, bytes]]:
    seed = f"{tag}-{index}".encode()
    files = {"law.json": (seed * (size // len(seed) + 1))[:size], "controller.c": seed + b"\n"}
    manifest = make_manifest(
        name=name,
        kind="test",
        spec={"tag": tag, "index": index},
        solver={"name": "t", "version": "0"},
        counts={"n_regions": index, "n_laws": 1, "depth": 1},
        stats={},
        files=files,
        build={"created": "2026-01-01T00:00:00Z", "compiler_sha256": "c0"},
    )
    return manifest, files


def main(root: str, name: str, count: int, size: int, tag: str) -> None:
    store = ArtefactStore(root, recover=False)  # recovery is the next opener's job
    for index in range(count):
        manifest, files = artefact(name, tag, index, size)
        version, created = store.write(name, manifest, files)
        assert created
        print(index, version, flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5])
