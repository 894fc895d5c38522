"""The bytes of an artefact version, and what makes two of them "the same".

A version folder holds ``manifest.json``, ``law.json``, ``runtime.json``,
``controller.c`` and ``controller.h``.  Every file but the manifest is a pure
function of (name, kind, spec, solver version): compiling the same spec twice
gives the same bytes.

The manifest records two things that are *not* functions of the spec: when the
version was made and how long it took.  They live in its ``build`` block, and the
version number lives in ``version``.  Everything else in the manifest is the
*content*; ``content_sha256`` is the sha256 of the content's canonical JSON
(:func:`content_digest`).  So "byte-identical artefact content" means: every file
but the manifest byte-identical, and the manifest identical outside ``build`` and
``version`` — which ``content_sha256`` certifies in one string.  The shipped
artefacts are checked against a rebuild in exactly this sense.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from ._settings import ARTEFACT_FORMAT

#: Manifest keys that are not content: they differ between two compiles of one spec.
NON_CONTENT_KEYS = ("version", "build", "content_sha256")


def canonical_json(value: Any) -> bytes:
    """Compact, key-sorted, UTF-8 JSON with no NaN: one byte string per value."""
    return json.dumps(
        value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    ).encode()


def pretty_json(value: Any) -> bytes:
    """Key-sorted, indented JSON ending in a newline: deterministic and readable on disk."""
    return (json.dumps(value, sort_keys=True, indent=2, ensure_ascii=False, allow_nan=False) + "\n").encode()


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def spec_digest(kind: str, spec: dict[str, Any]) -> str:
    """sha256 of the canonical JSON of ``{"kind", "spec"}``, the spec with its defaults filled in."""
    return sha256(canonical_json({"kind": kind, "spec": spec}))


def content_of(manifest: dict[str, Any]) -> dict[str, Any]:
    """The manifest without its non-content keys."""
    return {key: value for key, value in manifest.items() if key not in NON_CONTENT_KEYS}


def content_digest(manifest: dict[str, Any]) -> str:
    """sha256 of the canonical JSON of :func:`content_of`; it covers every file through their hashes."""
    return sha256(canonical_json(content_of(manifest)))


def file_entries(files: dict[str, bytes]) -> dict[str, dict[str, Any]]:
    """``{file: {"sha256", "bytes"}}`` for the manifest."""
    return {name: {"sha256": sha256(data), "bytes": len(data)} for name, data in sorted(files.items())}


def make_manifest(
    *,
    name: str,
    kind: str,
    spec: dict[str, Any],
    solver: dict[str, Any],
    counts: dict[str, int],
    stats: dict[str, Any],
    files: dict[str, bytes],
    build: dict[str, Any],
) -> dict[str, Any]:
    """The manifest of a version still to be numbered (``version`` is set by the store).

    ``counts`` are ``n_regions``, ``n_laws`` and ``depth``, kept at the top level (shared/DESIGN.md);
    ``stats`` holds the rest: the parameter domain and the validation against piqp.
    """
    manifest: dict[str, Any] = {
        "format": ARTEFACT_FORMAT,
        "name": name,
        "kind": kind,
        "spec": spec,
        "spec_sha256": spec_digest(kind, spec),
        "solver": solver,
        **counts,
        "stats": stats,
        "files": file_entries(files),
        "build": build,
        "version": None,
    }
    manifest["content_sha256"] = content_digest(manifest)
    return manifest
