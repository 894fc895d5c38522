"""The compiler core: exact mp-QP solution, search tree, evaluation and C export. Pure numerics."""

from ._settings import SolverSettings
from .errors import (
    ExplicitMPCError,
    InfeasibleProblemError,
    InvalidProblemError,
    LimitExceeded,
    RegionLimitExceeded,
    TimeLimitExceeded,
)
from .law import ExplicitLaw
from .problem import MPQP
from .region import CriticalRegion
from .solver import solve

__all__ = [
    "MPQP",
    "CriticalRegion",
    "ExplicitLaw",
    "ExplicitMPCError",
    "InfeasibleProblemError",
    "InvalidProblemError",
    "LimitExceeded",
    "RegionLimitExceeded",
    "SolverSettings",
    "TimeLimitExceeded",
    "solve",
]
