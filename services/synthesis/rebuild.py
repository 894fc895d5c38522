"""Rebuilding the shipped seed controllers (services/synthesis/seeds.py), and checking a rebuild.

"Byte-identical" is meant as in services/synthesis/artefact.py: every file but the manifest
identical, and the manifest identical outside ``version`` and ``build``.
"""

from __future__ import annotations

import pathlib

from ._settings import MANIFEST_FILE, VALIDATION_SAMPLES
from .artefact import content_of
from .pipeline import compile_artefact, prepare, solver_version
from .seeds import SEEDS
from .store import ArtefactStore, StoreError


def build_seed(store: ArtefactStore, name: str) -> tuple[int, bool]:
    """Compile seed ``name`` into ``store``; returns (version, created)."""
    kind, spec = SEEDS[name]
    manifest, files = compile_artefact(name, kind, spec, validation_samples=VALIDATION_SAMPLES)
    return store.write(name, manifest, files)


def rebuild_seeds(store: ArtefactStore) -> list[tuple[str, int, bool]]:
    """Every seed into ``store``, skipping the compile when its spec is stored already."""
    done = []
    for name, (kind, spec) in SEEDS.items():
        prepared = prepare(name, kind, spec)
        existing = store.find(name, spec_sha256=prepared.spec_sha256, solver_version=solver_version())
        if existing is not None:
            done.append((name, existing, False))
            continue
        done.append((name, *build_seed(store, name)))
    return done


def check_seeds(store: ArtefactStore, scratch: pathlib.Path) -> list[str]:
    """Compile every seed into a scratch store and compare with ``store``; returns the differences."""
    problems: list[str] = []
    fresh_store = ArtefactStore(scratch)
    for name, (kind, spec) in SEEDS.items():
        prepared = prepare(name, kind, spec)
        shipped_version = store.find(name, spec_sha256=prepared.spec_sha256, solver_version=solver_version())
        if shipped_version is None:
            problems.append(
                f"{name}: no stored version of this spec and solver version; run "
                "`empc artefacts rebuild` and commit artefacts/"
            )
            continue
        try:
            shipped = store.load(name, shipped_version)
        except StoreError as exc:
            problems.append(f"{name}: {exc}")
            continue
        fresh = fresh_store.load(name, build_seed(fresh_store, name)[0])
        if content_of(shipped.manifest) != content_of(fresh.manifest):
            keys = sorted(
                k
                for k in set(shipped.manifest) | set(fresh.manifest)
                if shipped.manifest.get(k) != fresh.manifest.get(k) and k not in ("version", "build")
            )
            problems.append(f"{name}: manifest content differs in {', '.join(keys)}")
        for file in sorted(set(shipped.files) | set(fresh.files)):
            if file != MANIFEST_FILE and shipped.files.get(file) != fresh.files.get(file):
                problems.append(f"{name}: {file} differs from a fresh compile")
    return problems
