"""Helpers of the closed-loop tests: a small artefact store, node processes, a watching Zenoh session.

Every process is started through :class:`services.runtime.process.Children` and stopped by the
fixtures' ``finally``, even when a test fails. All waits are bounded.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest
import zenoh

from services.bus import Command, Measurement, Status, decode_key, drive_selector, peer_config
from services.runtime.process import REPO_ROOT, Children, free_port
from tests.bus.processes import wait_for as wait_until

#: The test controller: paper A's EMPSC with a short horizon, so it compiles in seconds; and a second
#: version (another weight) to swap to.
SPEC_NAME = "loop-test"
SPECS = ({"N_p": 2}, {"N_p": 2, "r_weight": 0.02})
DRIVE = "t1"
#: Bounds of the waits (s). Starting a node imports numpy/scipy/zenoh: seconds on a loaded machine.
COMPILE_TIMEOUT_S = 300.0
READY_TIMEOUT_S = 90.0
RUN_TIMEOUT_S = 180.0


def compile_store(root: pathlib.Path) -> list[str]:
    """Compile the test specs into ``root``; returns their NAME@VERSION."""
    labels = []
    for spec in SPECS:
        spec_file = root.parent / f"spec-{len(labels)}.json"
        spec_file.write_text(json.dumps({"name": SPEC_NAME, "kind": "pmsm-empsc", "spec": spec}))
        done = subprocess.run(
            [sys.executable, "-m", "services.cli", "compile", str(spec_file), "--store", str(root)],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=COMPILE_TIMEOUT_S,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        labels.append(f"{SPEC_NAME}@{json.loads(done.stdout)['version']}")
    return labels


@dataclass
class Watch:
    """Every measurement, command and status of one drive, as a test session received them."""

    measurements: list[Measurement] = field(default_factory=list)
    commands: list[Command] = field(default_factory=list)
    statuses: list[Status] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_sample(self, sample: zenoh.Sample) -> None:
        message = decode_key(str(sample.key_expr), sample.payload.to_bytes())
        with self.lock:
            {Measurement: self.measurements, Command: self.commands, Status: self.statuses}.get(
                type(message), []
            ).append(message)

    def status_of(self, node: str) -> list[Status]:
        with self.lock:
            return [s for s in self.statuses if s.node == node]

    def last_status(self, node: str) -> Status | None:
        statuses = self.status_of(node)
        return statuses[-1] if statuses else None


class Loop:
    """A loopback Zenoh session (own rendezvous port) with its node processes and a watcher."""

    def __init__(self, folder: pathlib.Path, store: pathlib.Path) -> None:
        self.folder = folder
        self.store = store
        self.port = free_port()
        self.children = Children(folder / "logs")
        self.watch = Watch()
        self.session = zenoh.open(peer_config(self.port))
        self.subscriber = self.session.declare_subscriber(drive_selector(DRIVE), self.watch.on_sample)

    def zenoh_args(self) -> tuple[str, ...]:
        return ("--zenoh-port", str(self.port))

    def runtime(self, controller: str, *extra: str, name: str = "runtime", wait: bool = True) -> None:
        self.children.start(
            name,
            "services.runtime",
            "serve",
            "runtime",
            "--drive",
            DRIVE,
            "--controller",
            controller,
            "--store",
            str(self.store),
            *extra,
            *self.zenoh_args(),
        )
        if wait:
            self.children.wait_for_line(name, "ready", READY_TIMEOUT_S)

    def emulator(self, *extra: str, name: str = "emulator") -> None:
        self.children.start(
            name,
            "services.emulator",
            "serve",
            "emulator",
            "pmsm",
            "--drive",
            DRIVE,
            *extra,
            *self.zenoh_args(),
        )

    def wait_exit(self, name: str, timeout: float = RUN_TIMEOUT_S) -> int:
        child = self.children.children[name]
        try:
            return child.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            output = self.children.output(name)[-2000:]
            raise AssertionError(f"{name} still running after {timeout:g} s:\n{output}") from None

    def emulator_summary(self, name: str = "emulator") -> dict:
        """The counters the emulator printed when it finished."""
        for line in self.children.output(name).splitlines():
            if line.startswith("emulator: done "):
                return json.loads(line.removeprefix("emulator: done "))
        raise AssertionError(f"{name} printed no summary:\n{self.children.output(name)[-2000:]}")

    def close(self) -> None:
        try:
            self.children.stop_all()
        finally:
            self.subscriber.undeclare()
            self.session.close()


@pytest.fixture(scope="session")
def loop_store(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, list[str]]:
    """A store holding the two test versions (compiled once per test session)."""
    root = tmp_path_factory.mktemp("loop-store") / "store"
    return root, compile_store(root)


@pytest.fixture
def loop(tmp_path: pathlib.Path, loop_store: tuple[pathlib.Path, list[str]]) -> Iterator[Loop]:
    """A fresh loop; every process it started is stopped at teardown, whatever happened."""
    running = Loop(tmp_path, loop_store[0])
    try:
        yield running
    finally:
        running.close()


__all__ = ["DRIVE", "Loop", "Watch", "loop", "loop_store", "wait_until"]
