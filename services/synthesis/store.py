"""The artefact store: immutable, numbered, hashed versions under ``<root>/<name>/<version>/``.

Writes are atomic and safe under concurrent writers, in any number of processes:

1. the files are written and fsynced into ``<root>/.tmp/<pid>-<random>/``;
2. under an exclusive ``flock`` of ``<root>/.locks/<name>.lock`` the writer picks the
   next free number and renames the folder to ``<root>/<name>/<version>`` — rename is
   atomic, and onto an existing (non-empty) version it fails, so a version is never
   overwritten even if the lock were bypassed;
3. the parent folder is fsynced.

A writer killed with ``kill -9`` leaves at most a folder in ``.tmp``; it is never a
version, and the next :class:`ArtefactStore` opened on the root removes it (only when
its writer's pid is gone).  The kernel drops a dead process's ``flock``, so a crash
never leaves the store locked.

Reads verify: every file's sha256 against the manifest, and the manifest's own
``content_sha256``; a mismatch raises :class:`TamperedArtefactError`.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import pathlib
import re
import secrets
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from ._settings import MANIFEST_FILE, NAME_PATTERN
from .artefact import content_digest, pretty_json, sha256

_NAME = re.compile(NAME_PATTERN)
_VERSION = re.compile(r"^[1-9][0-9]{0,8}$")
TMP_DIR = ".tmp"
LOCK_DIR = ".locks"


class StoreError(Exception):
    """Base of the store's errors."""


class InvalidNameError(StoreError, ValueError):
    """A controller name or file name that is not a safe path component."""


class NotFoundError(StoreError, LookupError):
    """No such controller, version or file."""


class TamperedArtefactError(StoreError):
    """A stored version whose bytes do not match its manifest."""


def validate_name(name: str) -> str:
    """``name`` when it is a valid controller name, else InvalidNameError saying what is allowed."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise InvalidNameError(
            f"invalid controller name {name!r}: use 1-64 characters of a-z, 0-9, '.', '_' or '-', "
            "starting with a letter or digit"
        )
    return name


@dataclass(frozen=True)
class LoadedArtefact:
    """A verified version: its manifest and the bytes of every file."""

    manifest: dict[str, Any]
    files: dict[str, bytes]
    path: pathlib.Path


def _fsync_dir(path: pathlib.Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def pid_alive(pid: int) -> bool:
    """True when a process with this pid exists (it may belong to another user)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class ArtefactStore:
    """One store root.  Cheap to construct; holds no open files between calls."""

    def __init__(self, root: pathlib.Path | str, *, recover: bool = True) -> None:
        self.root = pathlib.Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        # Verified manifests by folder, with the (size, mtime) of every file at verification,
        # so a GET re-stats instead of re-hashing; any change to a file forces a re-hash.
        self._verified: dict[pathlib.Path, tuple[tuple[tuple[int, int], ...], dict[str, Any]]] = {}
        if recover:
            self.recover()

    # ----------------------------------------------------------------- housekeeping
    def recover(self) -> list[pathlib.Path]:
        """Remove temporary folders whose writer process is gone; returns what was removed."""
        removed = []
        tmp = self.root / TMP_DIR
        if not tmp.is_dir():
            return removed
        for entry in tmp.iterdir():
            pid_text = entry.name.split("-", 1)[0]
            if pid_text.isdigit() and pid_alive(int(pid_text)) and int(pid_text) != 0:
                continue
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
        return removed

    @contextlib.contextmanager
    def _lock(self, name: str) -> Iterator[None]:
        lock_dir = self.root / LOCK_DIR
        lock_dir.mkdir(exist_ok=True)
        fd = os.open(lock_dir / f"{name}.lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)  # closing drops the flock

    # ----------------------------------------------------------------- browsing
    def names(self) -> list[str]:
        return sorted(
            entry.name
            for entry in self.root.iterdir()
            if entry.is_dir() and _NAME.fullmatch(entry.name) and self.versions(entry.name)
        )

    def versions(self, name: str) -> list[int]:
        folder = self.root / validate_name(name)
        if not folder.is_dir():
            return []
        return sorted(
            int(entry.name)
            for entry in folder.iterdir()
            if _VERSION.fullmatch(entry.name) and (entry / MANIFEST_FILE).is_file()
        )

    def latest(self, name: str) -> int:
        versions = self.versions(name)
        if not versions:
            raise NotFoundError(f"no controller named {name!r} in the store {self.root}")
        return versions[-1]

    def resolve(self, name: str, version: int | str) -> int:
        """A version number from ``version``, which may be ``"latest"``."""
        if version == "latest":
            return self.latest(name)
        if isinstance(version, str):
            if not _VERSION.fullmatch(version):
                raise NotFoundError(f"invalid version {version!r}: use a positive integer or 'latest'")
            version = int(version)
        # One stat, not a listing: a version exists once its folder holds a manifest (rename is atomic).
        if version < 1 or not (self._folder(name, version) / MANIFEST_FILE).is_file():
            raise NotFoundError(f"controller {name!r} has no version {version}")
        return version

    def _folder(self, name: str, version: int) -> pathlib.Path:
        return self.root / validate_name(name) / str(int(version))

    # ----------------------------------------------------------------- verified reads
    def _read_manifest(self, folder: pathlib.Path) -> dict[str, Any]:
        try:
            manifest = json.loads((folder / MANIFEST_FILE).read_bytes())
        except (OSError, ValueError) as exc:
            raise TamperedArtefactError(f"{folder}: manifest.json is unreadable ({exc})") from None
        if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
            raise TamperedArtefactError(f"{folder}: manifest.json is not an artefact manifest")
        if manifest.get("content_sha256") != content_digest(manifest):
            raise TamperedArtefactError(
                f"{folder}: manifest.json was modified after it was written (content_sha256 does not "
                "match its content); the version cannot be trusted — delete it and compile the spec again"
            )
        return manifest

    def _verify_file(self, folder: pathlib.Path, manifest: dict[str, Any], file: str) -> bytes:
        entry = manifest["files"].get(file)
        if entry is None:
            raise NotFoundError(f"{folder.parent.name} version {folder.name} has no file {file!r}")
        try:
            data = (folder / file).read_bytes()
        except OSError as exc:
            raise TamperedArtefactError(f"{folder}: {file} is missing or unreadable ({exc})") from None
        if sha256(data) != entry.get("sha256"):
            raise TamperedArtefactError(
                f"{folder}: {file} does not match its sha256 in manifest.json (expected "
                f"{entry.get('sha256')}, found {sha256(data)}); the file was modified after the version "
                "was written — refusing to use it. Delete the version and compile the spec again."
            )
        return data

    def _stat_key(self, folder: pathlib.Path, manifest: dict[str, Any]) -> tuple[tuple[int, int], ...]:
        keys = [(0, folder.stat().st_mtime_ns)]  # the folder's mtime changes when a file is added or removed
        for file in [MANIFEST_FILE, *sorted(manifest["files"])]:
            try:
                st = (folder / file).stat()
            except OSError:
                return ()
            keys.append((st.st_size, st.st_mtime_ns))
        return tuple(keys)

    def verified_manifest(self, name: str, version: int | str) -> dict[str, Any] | None:
        """The manifest if this store verified the version before and no file changed since, else None.

        Costs a few ``stat`` calls, no hashing: cheap enough for the event loop.
        """
        try:
            folder = self._folder(name, self.resolve(name, version))
        except StoreError:
            return None
        cached = self._verified.get(folder)
        if cached is not None and cached[0] and cached[0] == self._stat_key(folder, cached[1]):
            return cached[1]
        return None

    def manifest(self, name: str, version: int | str) -> dict[str, Any]:
        """The verified manifest of one version (every file hashed the first time, then re-statted)."""
        cached = self.verified_manifest(name, version)
        if cached is not None:
            return cached
        return self.load(name, self.resolve(name, version)).manifest

    def read_file(self, name: str, version: int | str, file: str) -> bytes:
        """One verified file of a version (the manifest itself included)."""
        version = self.resolve(name, version)
        folder = self._folder(name, version)
        manifest = self._read_manifest(folder)
        if file == MANIFEST_FILE:
            return (folder / MANIFEST_FILE).read_bytes()
        return self._verify_file(folder, manifest, file)

    def load(self, name: str, version: int | str) -> LoadedArtefact:
        """A fully verified version; TamperedArtefactError names the first file that does not match."""
        version = self.resolve(name, version)
        folder = self._folder(name, version)
        manifest = self._read_manifest(folder)
        if manifest.get("name") != name or manifest.get("version") != version:
            raise TamperedArtefactError(
                f"{folder}: manifest.json names {manifest.get('name')!r} "
                f"version {manifest.get('version')!r}, "
                "not the folder it is in; it was moved or copied by hand"
            )
        files = {file: self._verify_file(folder, manifest, file) for file in sorted(manifest["files"])}
        extra = sorted(p.name for p in folder.iterdir() if p.name != MANIFEST_FILE and p.name not in files)
        if extra:
            raise TamperedArtefactError(f"{folder}: files not listed in manifest.json: {', '.join(extra)}")
        self._verified[folder] = (self._stat_key(folder, manifest), manifest)
        return LoadedArtefact(manifest=manifest, files=files, path=folder)

    def find(self, name: str, *, spec_sha256: str, compiler_sha256: str) -> int | None:
        """The version of ``name`` compiled from this spec by this very compiler code, if any."""
        for version in reversed(self.versions(name)):
            try:
                manifest = self._read_manifest(self._folder(name, version))
            except TamperedArtefactError:
                continue
            build = manifest.get("build") or {}
            if manifest.get("spec_sha256") == spec_sha256 and build.get("compiler_sha256") == compiler_sha256:
                return version
        return None

    # ----------------------------------------------------------------- the one write
    def write(self, name: str, manifest: dict[str, Any], files: dict[str, bytes]) -> tuple[int, bool]:
        """Store a new version; returns ``(version, created)``.

        ``manifest`` is the one from :func:`services.synthesis.artefact.make_manifest`.  When a
        version with the same ``content_sha256`` exists already it is returned with
        ``created = False`` and nothing is written.
        """
        validate_name(name)
        if manifest.get("name") != name:
            raise ValueError(f"manifest is for {manifest.get('name')!r}, not {name!r}")
        for file in files:
            if file == MANIFEST_FILE or "/" in file or file.startswith("."):
                raise InvalidNameError(f"invalid artefact file name {file!r}")
        tmp_root = self.root / TMP_DIR
        tmp_root.mkdir(exist_ok=True)
        tmp = tmp_root / f"{os.getpid()}-{secrets.token_hex(8)}"
        tmp.mkdir()
        try:
            for file, data in files.items():
                with open(tmp / file, "wb") as handle:
                    handle.write(data)
                    handle.flush()
                    os.fsync(handle.fileno())
            (self.root / name).mkdir(exist_ok=True)
            with self._lock(name):
                for version in self.versions(name):
                    try:
                        existing = self._read_manifest(self._folder(name, version))
                    except TamperedArtefactError:
                        continue
                    if existing.get("content_sha256") == manifest["content_sha256"]:
                        return version, False
                version = (self.versions(name) or [0])[-1] + 1
                while True:
                    numbered = dict(manifest, version=version)
                    with open(tmp / MANIFEST_FILE, "wb") as handle:
                        handle.write(pretty_json(numbered))
                        handle.flush()
                        os.fsync(handle.fileno())
                    _fsync_dir(tmp)
                    try:
                        os.rename(tmp, self.root / name / str(version))
                    except OSError as exc:
                        # Only a writer that bypassed the lock can get here; never overwrite.
                        if exc.errno in (errno.EEXIST, errno.ENOTEMPTY):
                            version += 1
                            continue
                        raise
                    break
                _fsync_dir(self.root / name)
                return version, True
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)

    def verify_all(self) -> dict[str, dict[int, str | None]]:
        """``{name: {version: None if intact else the error}}`` over the whole store."""
        report: dict[str, dict[int, str | None]] = {}
        for name in self.names():
            report[name] = {}
            for version in self.versions(name):
                try:
                    self.load(name, version)
                    report[name][version] = None
                except StoreError as exc:
                    report[name][version] = str(exc)
        return report
