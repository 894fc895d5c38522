"""Fixtures of these tests: ``processes`` starts real children and always stops them."""

from tests.bus.processes import processes  # noqa: F401 - a fixture, found by name
