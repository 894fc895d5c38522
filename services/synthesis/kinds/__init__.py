"""The registry of controller kinds: what a spec of each kind looks like and how it becomes an mp-QP.

A kind is one module in this package that defines ``KIND = Kind(...)``.  The service,
the store and the CLI know kinds only through :func:`registry`, so adding a kind
(paper B's LCL inverter is next) means adding one file here and nothing else.

A kind does no numerics itself: its ``build`` calls a problem builder from
``services.control`` (or, for ``mpqp``, passes the raw problem through).
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from services.explicit.problem import MPQP

from .._settings import (
    CEILING_MAX_REGIONS,
    CEILING_TIME_LIMIT,
    DEFAULT_MAX_REGIONS,
    DEFAULT_TIME_LIMIT,
)


class Limits(BaseModel):
    """Synthesis limits; a compile that exceeds one fails with a message saying which."""

    model_config = ConfigDict(extra="forbid")

    max_regions: int = Field(
        DEFAULT_MAX_REGIONS,
        ge=1,
        le=CEILING_MAX_REGIONS,
        description="Abort after this many critical regions.",
    )
    time_limit: float = Field(
        DEFAULT_TIME_LIMIT,
        gt=0,
        le=CEILING_TIME_LIMIT,
        description="Abort after this many seconds of exploration (s).",
    )


class SpecBase(BaseModel):
    """Fields every spec carries, whatever its kind."""

    model_config = ConfigDict(extra="forbid")

    limits: Limits = Field(default_factory=Limits)


@dataclass(frozen=True)
class BuiltController:
    """What a kind hands to the compiler.

    Attributes
    ----------
    problem: the mp-QP in θ.
    outputs: indices of z that the controller applies (None: all of z).
    parameter_names: one name per entry of θ, in order (they go into the manifest).
    output_names: one name per applied output.
    runtime: JSON-ready configuration a runtime needs besides the law (sample time,
        observer gains, limits, how θ is assembled).  It becomes ``runtime.json``.
    """

    problem: MPQP
    outputs: tuple[int, ...] | None
    parameter_names: tuple[str, ...]
    output_names: tuple[str, ...]
    runtime: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Kind:
    """One kind of controller spec.

    Attributes
    ----------
    name: the ``kind`` field of a request, e.g. ``"pmsm-empsc"``.
    spec_model: the pydantic model of the ``spec`` field (a :class:`SpecBase`).
    build: turns a validated spec into the mp-QP and its runtime configuration.
    summary: one line for the API documentation.
    """

    name: str
    spec_model: type[SpecBase]
    build: Callable[[Any], BuiltController]
    summary: str


@functools.cache
def registry() -> dict[str, Kind]:
    """Every kind defined by a module of this package, by name (sorted)."""
    kinds: dict[str, Kind] = {}
    for module_info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if module_info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{module_info.name}")
        kind = getattr(module, "KIND", None)
        if isinstance(kind, Kind):
            if kind.name in kinds:
                raise RuntimeError(f"kind {kind.name!r} is defined twice (second in {module.__name__})")
            kinds[kind.name] = kind
    return dict(sorted(kinds.items()))


def get_kind(name: str) -> Kind:
    """The kind called ``name``; KeyError lists the known ones."""
    kinds = registry()
    if name not in kinds:
        raise KeyError(f"unknown kind {name!r}; known kinds: {', '.join(kinds)}")
    return kinds[name]


def kind_names() -> Sequence[str]:
    return tuple(registry())
