"""Fixtures of the bus tests."""

from __future__ import annotations

import pytest

from tests.bus.processes import Processes


@pytest.fixture
def processes(tmp_path):
    group = Processes(tmp_path)
    try:
        yield group
    finally:
        group.stop_all()
