"""Fixtures of the synthesis tests: real services on loopback, stopped even when a test fails."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from .server import Server

TOKEN = "test-token-9f2c"


@pytest.fixture
def start_server(tmp_path_factory) -> Iterator[Callable[..., Server]]:
    """``start_server(store=None, env=None, workers=1)``: a started service; all are stopped at teardown."""
    started: list[Server] = []

    def start(store=None, env: dict[str, str] | None = None, workers: int = 1) -> Server:
        folder = tmp_path_factory.mktemp("synthesis")
        server = Server(
            store=store or folder / "store", log=folder / "server.log", env=env or {}, workers=workers
        )
        started.append(server)
        return server.start()

    try:
        yield start
    finally:
        for server in started:
            server.stop()


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[Server]:
    """One open service (no token) shared by a module's tests."""
    folder = tmp_path_factory.mktemp("synthesis-shared")
    service = Server(store=folder / "store", log=folder / "server.log", workers=1)
    try:
        yield service.start()
    finally:
        service.stop()
