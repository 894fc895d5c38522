"""The artefact store: atomic numbered writes across processes, crash recovery, tamper refusal."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from services.synthesis.store import ArtefactStore, InvalidNameError, NotFoundError, TamperedArtefactError

from .server import REPO_ROOT
from .store_writer import artefact

#: Seconds any child writer may take.
WRITER_TIMEOUT_S = 120.0


def _writer(root: pathlib.Path, name: str, count: int, size: int, tag: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tests.synthesis.store_writer", str(root), name, str(count), str(size), tag],
        cwd=REPO_ROOT,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=WRITER_TIMEOUT_S)


def test_write_read_and_dedupe(tmp_path):
    store = ArtefactStore(tmp_path)
    manifest, files = artefact("ctl", "a", 0, 100)
    assert store.write("ctl", manifest, files) == (1, True)
    assert store.write("ctl", manifest, files) == (1, False)  # same content: stored once
    assert store.write("ctl", *artefact("ctl", "a", 1, 100)) == (2, True)
    loaded = store.load("ctl", "latest")
    assert loaded.manifest["version"] == 2 and loaded.files["controller.c"] == b"a-1\n"
    assert store.names() == ["ctl"] and store.versions("ctl") == [1, 2]
    assert store.find("ctl", spec_sha256=manifest["spec_sha256"], compiler_sha256="c0") == 1
    with pytest.raises(NotFoundError):
        store.load("ctl", 3)
    for bad in ("../x", "a/b", "x\x00", "\n", ".hidden", "A"):
        with pytest.raises(InvalidNameError):
            store.versions(bad)


@pytest.mark.parametrize("tamper", ["file", "manifest", "extra", "missing"])
def test_a_tampered_version_is_refused(tmp_path, tamper):
    store = ArtefactStore(tmp_path)
    version, _ = store.write("ctl", *artefact("ctl", "t", 0, 1000))
    store.load("ctl", version)
    folder = tmp_path / "ctl" / str(version)
    if tamper == "file":
        (folder / "law.json").write_bytes(b"t-0" + (folder / "law.json").read_bytes()[3:-1] + b"X")
    elif tamper == "manifest":
        manifest = json.loads((folder / "manifest.json").read_text())
        manifest["n_regions"] = 12345
        (folder / "manifest.json").write_text(json.dumps(manifest))
    elif tamper == "extra":
        (folder / "payload.sh").write_text("echo hi")
    else:
        (folder / "controller.c").unlink()
    with pytest.raises(TamperedArtefactError) as error:
        ArtefactStore(tmp_path).load("ctl", version)
    assert str(folder) in str(error.value)
    with pytest.raises(TamperedArtefactError):
        store.manifest("ctl", version)  # the cached verification notices the change too
    assert ArtefactStore(tmp_path).verify_all()["ctl"][version] is not None


def test_concurrent_writers_get_distinct_whole_versions(tmp_path):
    count = 15
    writers = [_writer(tmp_path, "shared", count, 200_000, tag) for tag in ("p", "q")]
    try:
        outputs = [w.communicate(timeout=WRITER_TIMEOUT_S) for w in writers]
    finally:
        for w in writers:
            _stop(w)
    assert all(w.returncode == 0 for w in writers), outputs
    versions = [int(line.split()[1]) for out, _ in outputs for line in out.splitlines()]
    assert sorted(versions) == list(range(1, 2 * count + 1))  # distinct, no gaps, none lost
    store = ArtefactStore(tmp_path)
    assert all(error is None for error in store.verify_all()["shared"].values())
    tags = sorted(store.load("shared", v).manifest["spec"]["tag"] for v in versions)
    assert tags == ["p"] * count + ["q"] * count


def test_kill_9_mid_write_leaves_no_partial_version(tmp_path):
    # Files of 8 MB make each write long enough that SIGKILL lands inside one, most of the time.
    writer = _writer(tmp_path, "crash", 1000, 8_000_000, "k")
    try:
        deadline = time.monotonic() + WRITER_TIMEOUT_S
        while not list((tmp_path / ".tmp").glob("*")) or not (tmp_path / "crash").is_dir():
            assert time.monotonic() < deadline and writer.poll() is None, writer.stderr.read()
            time.sleep(0.001)
        time.sleep(0.3)
        os.killpg(writer.pid, signal.SIGKILL)
        writer.wait(timeout=WRITER_TIMEOUT_S)
    finally:
        _stop(writer)
    leftovers = list((tmp_path / ".tmp").iterdir())
    store = ArtefactStore(tmp_path)  # a restart: recovery runs on open
    assert not list((tmp_path / ".tmp").iterdir()), (
        "the temporary folder of the killed writer was not removed"
    )
    report = store.verify_all().get("crash", {})
    assert all(error is None for error in report.values()), report
    assert sorted(report) == list(range(1, len(report) + 1))
    # Every entry of the controller's folder is a whole version.
    assert sorted(int(p.name) for p in (tmp_path / "crash").iterdir()) == sorted(report)
    print(f"killed with {len(report)} whole versions and {len(leftovers)} partial write(s) left to recover")
