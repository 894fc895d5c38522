"""Where the runtime gets its artefact: the store folder, the synthesis service over HTTP, or Zenoh.

Whatever the source, the bytes end up in an :class:`~services.synthesis.ArtefactStore` and are read
back with ``ArtefactStore.load``, so one piece of code checks every hash (the store's), and a
tampered or truncated artefact is refused the same way from every source.

The Zenoh source is the queryable ``empc/artefacts/<name>/<version>`` (shared/DESIGN.md); this
module also serves it from a store (:func:`serve_artefacts`, ``empc serve artefacts``). A reply is
JSON ``{"manifest": {...}, "files": {file: base64}}``.
"""

from __future__ import annotations

import base64
import json
import pathlib
import tempfile
import threading
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass
from typing import Any

import zenoh

from services.bus import artefact_key
from services.runtime._settings import FETCH_TIMEOUT_S
from services.synthesis import ArtefactStore, LoadedArtefact, NotFoundError, TamperedArtefactError

#: Name of the manifest in a version folder (the store's layout).
_MANIFEST = "manifest.json"


class ArtefactUnavailable(RuntimeError):
    """The artefact cannot be fetched or does not verify; the message says what to do."""


@dataclass(frozen=True)
class ControllerRef:
    """``NAME[@VERSION]``; version ``latest`` when omitted."""

    name: str
    version: str = "latest"

    @classmethod
    def parse(cls, text: str) -> ControllerRef:
        name, _, version = text.partition("@")
        if not name:
            raise ValueError(f"controller {text!r}: expected NAME or NAME@VERSION")
        return cls(name, version or "latest")

    def __str__(self) -> str:
        return f"{self.name}@{self.version}"


def label(loaded: LoadedArtefact) -> str:
    """``NAME@VERSION`` of a loaded artefact, as commands and statuses name it."""
    return f"{loaded.manifest['name']}@{loaded.manifest['version']}"


def load_from_store(root: pathlib.Path | str, ref: ControllerRef) -> LoadedArtefact:
    """A verified version from the store folder ``root``."""
    store = ArtefactStore(root, recover=False)
    try:
        return store.load(ref.name, ref.version)
    except TamperedArtefactError as error:
        raise ArtefactUnavailable(f"refusing artefact {ref}: {error}") from None
    except NotFoundError as error:
        raise ArtefactUnavailable(f"artefact {ref} not found in {root}: {error}") from None


def _verify_bytes(manifest: dict[str, Any], files: dict[str, bytes], ref: ControllerRef) -> LoadedArtefact:
    """Write fetched bytes into a scratch store and read them back through the store's verification."""
    name, version = manifest.get("name"), manifest.get("version")
    if name != ref.name or (ref.version != "latest" and str(version) != ref.version):
        raise ArtefactUnavailable(f"asked for {ref}, received a manifest of {name}@{version}")
    scratch = pathlib.Path(tempfile.mkdtemp(prefix="empc-artefact-"))
    folder = scratch / str(name) / str(version)
    try:
        folder.mkdir(parents=True)
        (folder / _MANIFEST).write_text(json.dumps(manifest))
        for file, data in files.items():
            if "/" in file or file.startswith("."):
                raise ArtefactUnavailable(f"artefact {ref} names an unsafe file {file!r}")
            (folder / file).write_bytes(data)
        loaded = ArtefactStore(scratch, recover=False).load(str(name), str(version))
    except (TamperedArtefactError, NotFoundError) as error:
        raise ArtefactUnavailable(f"refusing artefact {ref}: {error}") from None
    # The bytes are in memory; the scratch folder is not needed any more.
    for path in sorted(scratch.rglob("*"), reverse=True):
        path.unlink() if path.is_file() else path.rmdir()
    scratch.rmdir()
    return LoadedArtefact(manifest=loaded.manifest, files=loaded.files, path=pathlib.Path(f"{ref}"))


def _get(url: str, token: str | None) -> bytes:
    request = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"} if token else {})
    try:
        with urllib.request.urlopen(request, timeout=FETCH_TIMEOUT_S) as response:
            return response.read()
    except urllib.error.HTTPError as error:
        raise ArtefactUnavailable(f"GET {url}: HTTP {error.code} {error.read()[:300]!r}") from None
    except (urllib.error.URLError, TimeoutError) as error:
        raise ArtefactUnavailable(f"GET {url}: {error}") from None


def load_over_http(server: str, ref: ControllerRef, token: str | None = None) -> LoadedArtefact:
    """A version from the synthesis service at ``server`` (e.g. http://127.0.0.1:8000), verified."""
    base = f"{server.rstrip('/')}/v1/controllers/{urllib.parse.quote(ref.name)}/versions/"
    manifest = json.loads(_get(base + urllib.parse.quote(ref.version), token))
    version = manifest.get("version")
    files = {
        file: _get(f"{base}{version}/files/{urllib.parse.quote(file)}", token)
        for file in manifest.get("files", {})
    }
    return _verify_bytes(manifest, files, ref)


def encode_reply(loaded: LoadedArtefact) -> bytes:
    """The payload of a Zenoh artefact reply."""
    return json.dumps(
        {
            "manifest": loaded.manifest,
            "files": {file: base64.b64encode(data).decode() for file, data in loaded.files.items()},
        }
    ).encode()


def load_over_zenoh(session: zenoh.Session, ref: ControllerRef) -> LoadedArtefact:
    """A version from the queryable ``empc/artefacts/<name>/<version>``, verified."""
    key = artefact_key(ref.name, ref.version)
    for reply in session.get(key, timeout=FETCH_TIMEOUT_S):
        if reply.ok is None:
            raise ArtefactUnavailable(f"{key}: {reply.err.payload.to_string()}")
        body = json.loads(reply.ok.payload.to_bytes())
        files = {file: base64.b64decode(text) for file, text in body["files"].items()}
        return _verify_bytes(body["manifest"], files, ref)
    raise ArtefactUnavailable(
        f"no artefact server answered {key} within {FETCH_TIMEOUT_S:g} s "
        "(start one with `empc serve artefacts`)"
    )


def serve_artefacts(session: zenoh.Session, root: pathlib.Path | str) -> zenoh.Queryable:
    """Answer ``empc/artefacts/<name>/<version>`` from the store ``root`` (verified on every read)."""
    store = ArtefactStore(root, recover=False)
    lock = threading.Lock()

    def on_query(query: zenoh.Query) -> None:
        parts = str(query.key_expr).split("/")
        try:
            if len(parts) != 4:
                raise NotFoundError(f"{query.key_expr}: expected empc/artefacts/<name>/<version>")
            with lock:
                loaded = store.load(parts[2], parts[3])
            # The reply must be on the key asked for ("latest" included); the manifest says which version.
            query.reply(query.key_expr, encode_reply(loaded))
        except (NotFoundError, TamperedArtefactError, ValueError) as error:
            query.reply_err(str(error))

    return session.declare_queryable("empc/artefacts/*/*", on_query)


def load_artefact(
    ref: ControllerRef,
    *,
    store: pathlib.Path | str | None = None,
    server: str | None = None,
    token: str | None = None,
    session: zenoh.Session | None = None,
) -> LoadedArtefact:
    """From the HTTP ``server`` when given, else Zenoh when ``session`` is given, else the ``store``."""
    if server:
        return load_over_http(server, ref, token)
    if session is not None:
        return load_over_zenoh(session, ref)
    if store is None:
        raise ValueError("no artefact source: give a store folder, a server URL or a Zenoh session")
    return load_from_store(store, ref)
