"""A real synthesis service for the tests: `empc serve synthesis` in its own session, always stopped."""

from __future__ import annotations

import os
import pathlib
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import httpx

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
#: Seconds the service gets to answer /healthz after it is started.
START_TIMEOUT_S = 60.0
#: Seconds it gets to exit after SIGTERM before its process group is killed.
STOP_GRACE_S = 10.0
#: Timeout of every HTTP request a test makes (s).
HTTP_TIMEOUT_S = 30.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@dataclass
class Server:
    """One running service; ``stop`` (or ``kill``) ends it and its compile workers."""

    store: pathlib.Path
    log: pathlib.Path
    env: dict[str, str] = field(default_factory=dict)
    workers: int = 1
    port: int = 0
    process: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> Server:
        self.port = free_port()
        with self.log.open("ab") as log:
            self.process = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "services.cli",
                    "serve",
                    "synthesis",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(self.port),
                    "--store",
                    str(self.store),
                    "--workers",
                    str(self.workers),
                ],
                cwd=REPO_ROOT,
                env={**os.environ, "PYTHONPATH": str(REPO_ROOT), **self.env},
                stdout=log,
                stderr=log,
                start_new_session=True,
            )
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(
                    f"synthesis service exited with {self.process.returncode}:\n{self.log.read_text()}"
                )
            try:
                if httpx.get(self.url + "/healthz", timeout=1.0).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(
            f"synthesis service did not answer within {START_TIMEOUT_S} s:\n{self.log.read_text()}"
        )

    def client(self, token: str | None = None) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=HTTP_TIMEOUT_S)

    def kill(self) -> None:
        """SIGKILL the service and its workers (its whole process group), as a crash would."""
        if self.process is not None and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(timeout=STOP_GRACE_S)

    def stop(self) -> None:
        if self.process is None or self.process.poll() is not None:
            return
        os.killpg(self.process.pid, signal.SIGTERM)
        try:
            self.process.wait(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(self.process.pid, signal.SIGKILL)  # workers left behind, if any
        except ProcessLookupError:
            pass
        if self.process.poll() is None:
            self.process.wait(timeout=STOP_GRACE_S)


def wait_job(client: httpx.Client, job: dict[str, Any], timeout: float = 120.0) -> dict[str, Any]:
    """Poll a job until it succeeds or fails."""
    deadline = time.monotonic() + timeout
    while job["state"] not in ("succeeded", "failed"):
        if time.monotonic() > deadline:
            raise AssertionError(f"job {job['job']} still {job['state']} after {timeout} s")
        time.sleep(0.05)
        job = client.get(f"/v1/jobs/{job['job']}").json()
    return job
