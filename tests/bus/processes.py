"""Real child processes for the integration tests: started in their own session, always stopped."""

from __future__ import annotations

import os
import pathlib
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
#: Seconds a child gets to exit after SIGTERM before it is killed.
STOP_GRACE_S = 5.0


def free_port() -> int:
    """A TCP port on loopback that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_for(predicate: Callable[[], bool], timeout: float, what: str, interval: float = 0.02) -> None:
    """Poll ``predicate`` until it holds; fail the test after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Processes:
    """Starts Python children with the repository importable and stops every one of them."""

    def __init__(self, log_dir: pathlib.Path) -> None:
        self.log_dir = log_dir
        self.children: list[subprocess.Popen] = []
        self._logs: dict[int, tuple[pathlib.Path, pathlib.Path]] = {}

    def python(
        self, *args: str, env: dict[str, str] | None = None, name: str | None = None
    ) -> subprocess.Popen:
        """Start ``python ARGS`` with stdout and stderr in ``log_dir/<name>.out|.err``."""
        name = name or f"child{len(self.children)}"
        out, err = self.log_dir / f"{name}.out", self.log_dir / f"{name}.err"
        with out.open("wb") as stdout, err.open("wb") as stderr:
            child = subprocess.Popen(
                [sys.executable, *args],
                cwd=REPO_ROOT,
                env={**os.environ, "PYTHONPATH": str(REPO_ROOT), **(env or {})},
                stdout=stdout,
                stderr=stderr,
                start_new_session=True,
            )
        self.children.append(child)
        self._logs[child.pid] = (out, err)
        return child

    def output(self, child: subprocess.Popen) -> str:
        return self._logs[child.pid][0].read_text()

    def errors(self, child: subprocess.Popen) -> str:
        return self._logs[child.pid][1].read_text()

    def stop_all(self) -> None:
        for child in self.children:
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
        for child in self.children:
            try:
                child.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                os.killpg(child.pid, signal.SIGKILL)
                child.wait(timeout=STOP_GRACE_S)


@pytest.fixture
def processes(tmp_path: pathlib.Path):
    """A :class:`Processes` whose children are all stopped when the test ends, passed or failed."""
    group = Processes(tmp_path)
    try:
        yield group
    finally:
        group.stop_all()
