"""Fixtures of the closed-loop tests (tests/integration/loop.py)."""

from tests.integration.loop import loop, loop_store  # noqa: F401 - fixtures, found by name
