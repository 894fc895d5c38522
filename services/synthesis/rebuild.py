"""Rebuilding the shipped seed controllers (services/synthesis/seeds.py), and checking a rebuild.

"Byte-identical" is meant as in services/synthesis/artefact.py: every file but the manifest
identical, and the manifest identical outside ``version`` and ``build``.  The shipped version of a
seed is the latest version of its name in the store.
"""

from __future__ import annotations

import pathlib

from ._settings import MANIFEST_FILE, VALIDATION_SAMPLES
from .artefact import content_of
from .pipeline import compile_artefact, compiler_fingerprint, prepare
from .seeds import SEEDS
from .store import ArtefactStore, StoreError


def build_seed(store: ArtefactStore, name: str) -> tuple[int, bool]:
    """Compile seed ``name`` into ``store``; returns (version, created)."""
    kind, spec = SEEDS[name]
    manifest, files = compile_artefact(name, kind, spec, validation_samples=VALIDATION_SAMPLES)
    return store.write(name, manifest, files)


def rebuild_seeds(store: ArtefactStore) -> list[tuple[str, int, bool]]:
    """Every seed into ``store``.  The compile is skipped only when this very compiler code already
    compiled the spec; otherwise it runs, and the store keeps a new version only if the bytes differ."""
    done = []
    for name, (kind, spec) in SEEDS.items():
        prepared = prepare(name, kind, spec)
        existing = store.find(name, spec_sha256=prepared.spec_sha256, compiler_sha256=compiler_fingerprint())
        done.append((name, existing, False) if existing is not None else (name, *build_seed(store, name)))
    return done


def check_seeds(store: ArtefactStore, scratch: pathlib.Path) -> list[str]:
    """Compile every seed into a scratch store and compare with the shipped one; returns the differences."""
    problems: list[str] = []
    fresh_store = ArtefactStore(scratch)
    for name in SEEDS:
        try:
            shipped = store.load(name, "latest")
        except StoreError as exc:
            problems.append(f"{name}: {exc}; run `empc artefacts rebuild` and commit artefacts/")
            continue
        fresh = fresh_store.load(name, build_seed(fresh_store, name)[0])
        if content_of(shipped.manifest) != content_of(fresh.manifest):
            keys = sorted(
                key
                for key in set(content_of(shipped.manifest)) | set(content_of(fresh.manifest))
                if shipped.manifest.get(key) != fresh.manifest.get(key)
            )
            problems.append(
                f"{name}: manifest content differs in {', '.join(keys)}; the compiler's output "
                "changed: run `empc artefacts rebuild` and commit artefacts/"
            )
        for file in sorted(set(shipped.files) | set(fresh.files)):
            if file != MANIFEST_FILE and shipped.files.get(file) != fresh.files.get(file):
                problems.append(f"{name}: {file} differs from a fresh compile")
    return problems
