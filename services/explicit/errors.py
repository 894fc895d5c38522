"""Exceptions raised by the compiler core; each message says what to change."""

from __future__ import annotations


class ExplicitMPCError(Exception):
    """Base class of every error the compiler core raises on purpose."""


class InvalidProblemError(ExplicitMPCError, ValueError):
    """The mp-QP data are malformed: wrong shapes, non-finite entries, H not positive definite."""


class InfeasibleProblemError(ExplicitMPCError):
    """No parameter in the parameter set admits a feasible decision z."""


class LimitExceeded(ExplicitMPCError):
    """A synthesis limit was hit before the partition was complete."""

    def __init__(self, limit: str, value: float, regions_found: int) -> None:
        self.limit = limit
        self.value = value
        self.regions_found = regions_found
        super().__init__(
            f"{limit} limit of {value:g} exceeded after {regions_found} critical regions; "
            f"raise {limit} or simplify the problem "
            "(shorter horizon, fewer constraints, smaller parameter box)"
        )


class RegionLimitExceeded(LimitExceeded):
    """More critical regions than ``SolverSettings.max_regions``."""

    def __init__(self, value: int, regions_found: int) -> None:
        super().__init__("max_regions", value, regions_found)


class TimeLimitExceeded(LimitExceeded):
    """Exploration took longer than ``SolverSettings.time_limit`` seconds."""

    def __init__(self, value: float, regions_found: int) -> None:
        super().__init__("time_limit", value, regions_found)
