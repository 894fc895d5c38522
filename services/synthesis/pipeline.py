"""The steps from a request to an artefact's bytes: validate, build, solve, validate, export.

:func:`prepare` runs in the API process (pydantic and the cheap problem construction
only, so a bad spec is a 422 before any job exists); :func:`compile_artefact` runs in
a worker process.  Neither touches the store; the caller writes the result.
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import importlib.metadata
import pathlib
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError

from services.explicit._settings import SolverSettings
from services.explicit.errors import (
    ExplicitMPCError,
    InfeasibleProblemError,
    InvalidProblemError,
    LimitExceeded,
)

from ._settings import (
    ARTEFACT_FILES,
    C_BASENAME,
    C_HEADER,
    C_SOURCE,
    LAW_FILE,
    RUNTIME_FILE,
    VALIDATION_DIGITS,
    VALIDATION_SEED,
    WORKER_MEMORY_LIMIT,
)
from .artefact import canonical_json, make_manifest, pretty_json, spec_digest
from .kinds import BuiltController, Kind, SpecBase, get_kind
from .store import validate_name

#: Progress callback of a compile: regions found so far.
Progress = Callable[[int], None]


class SpecError(ValueError):
    """A request that cannot be compiled; ``errors`` are FastAPI-style ``{loc, msg, type}`` items."""

    def __init__(self, errors: list[dict[str, Any]]) -> None:
        self.errors = errors
        super().__init__("; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errors))


class CompileFailure(Exception):
    """A compile that failed for a reason the user can act on (picklable: message only)."""


def solver_version() -> str:
    """The version of the compiler that produced an artefact (the empc distribution)."""
    try:
        return importlib.metadata.version("empc")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


#: The code whose every byte can change an artefact: the compiler, the problem builders, the kinds and
#: the assembly of the files (relative to the ``services`` package).
_COMPILER_SOURCES = (
    "explicit",
    "control",
    "synthesis/kinds",
    "synthesis/pipeline.py",
    "synthesis/artefact.py",
)


@functools.cache
def compiler_fingerprint() -> str:
    """sha256 over the source of everything that shapes an artefact (see ``_COMPILER_SOURCES``).

    It goes into a manifest's ``build`` block, not its content, and keys the "already compiled"
    look-up: after any change to that code a spec is compiled again, and the store still keeps it
    once when the bytes come out the same.
    """
    root = pathlib.Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for source in _COMPILER_SOURCES:
        path = root / source
        for file in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(file.relative_to(root).as_posix().encode() + b"\0" + file.read_bytes() + b"\0")
    return digest.hexdigest()


@dataclass(frozen=True)
class Prepared:
    """A validated request: the spec with its defaults filled in, and its digest."""

    name: str
    kind: Kind
    spec: SpecBase
    spec_json: dict[str, Any]
    spec_sha256: str
    built: BuiltController


def _guess_field(message: str, model: type[SpecBase]) -> list[str]:
    # The mp-QP validation messages start with the offending field ("H must be ..."); use it as the path.
    first = message.split(" ", 1)[0].rstrip(":,")
    return [first] if first in model.model_fields else []


def prepare(name: object, kind_name: object, spec: object) -> Prepared:
    """Validate a request; SpecError carries the path of every offending field."""
    errors: list[dict[str, Any]] = []
    try:
        validate_name(name)  # type: ignore[arg-type]
    except ValueError as exc:
        errors.append({"loc": ["name"], "msg": str(exc), "type": "value_error"})
    try:
        kind = get_kind(kind_name)  # type: ignore[arg-type]
    except (KeyError, TypeError) as exc:
        errors.append({"loc": ["kind"], "msg": str(exc).strip("'\""), "type": "value_error"})
        raise SpecError(errors) from None
    try:
        model = kind.spec_model.model_validate(spec if spec is not None else {})
    except ValidationError as exc:
        errors.extend(
            {"loc": ["spec", *err["loc"]], "msg": err["msg"], "type": err["type"]} for err in exc.errors()
        )
        raise SpecError(errors) from None
    try:
        built = kind.build(model)
    except (InvalidProblemError, InfeasibleProblemError, ValueError) as exc:
        errors.append(
            {
                "loc": ["spec", *_guess_field(str(exc), kind.spec_model)],
                "msg": str(exc),
                "type": "value_error",
            }
        )
        raise SpecError(errors) from None
    if errors:
        raise SpecError(errors)
    spec_json = model.model_dump(mode="json")
    return Prepared(
        name=name,
        kind=kind,
        spec=model,
        spec_json=spec_json,  # type: ignore[arg-type]
        spec_sha256=spec_digest(kind.name, spec_json),
        built=built,
    )


def _round(value: float) -> float:
    return float(f"{value:.{VALIDATION_DIGITS}g}")


def validate_law(
    law: Any, built: BuiltController, samples: int, seed: int = VALIDATION_SEED
) -> dict[str, Any]:
    """Compare the law with the online QP (piqp, through ``services.explicit.online``) at random θ.

    θ is drawn uniformly from the parameter box with a fixed seed; points outside the extra
    parameter constraints are skipped.  ``worst_abs_error`` is the largest |law − piqp| over the
    applied outputs where both are feasible; ``uncovered`` counts θ where piqp is feasible but the
    law answers None, ``extrapolated`` the reverse.
    """
    from services.explicit.online import PointSolver

    problem = built.problem
    outputs = list(built.outputs) if built.outputs is not None else list(range(problem.nz))
    rng = np.random.default_rng(seed)
    thetas = rng.uniform(problem.theta_min, problem.theta_max, size=(samples, problem.ntheta))
    if problem.A_theta.shape[0]:
        thetas = thetas[np.all(thetas @ problem.A_theta.T <= problem.b_theta, axis=1)]
    values = law.evaluate(thetas) if len(thetas) else np.zeros((0, len(outputs)))
    oracle = PointSolver(problem)
    worst, both, uncovered, extrapolated = 0.0, 0, 0, 0
    for theta, value in zip(thetas, values, strict=True):
        z = oracle(theta)
        law_feasible = bool(np.all(np.isfinite(value)))
        if z is None:
            extrapolated += int(law_feasible)
            continue
        if not law_feasible:
            uncovered += 1
            continue
        both += 1
        worst = max(worst, float(np.max(np.abs(value - z[outputs]))))
    return {
        "reference": f"piqp {importlib.metadata.version('piqp')}",
        "samples": int(samples),
        "seed": int(seed),
        "compared": both,
        "worst_abs_error": _round(worst),
        "uncovered": uncovered,
        "extrapolated": extrapolated,
    }


def _failure_message(exc: BaseException) -> str:
    if isinstance(exc, LimitExceeded):
        return str(exc) + " (set spec.limits.max_regions / spec.limits.time_limit)"
    if isinstance(exc, InfeasibleProblemError):
        return f"the problem is infeasible for every parameter in the box: {exc}; widen the limits or the box"
    if isinstance(exc, MemoryError):
        return (
            f"the compile ran out of memory (a compile process may use {WORKER_MEMORY_LIMIT / 2**30:g} GiB); "
            "lower spec.limits.max_regions or simplify the problem"
        )
    if isinstance(exc, ExplicitMPCError):
        return str(exc)
    return (
        f"internal error while compiling ({type(exc).__name__}: {exc}); "
        "this is a bug, please report it with the spec"
    )


def compile_artefact(
    name: str,
    kind_name: str,
    spec: dict[str, Any],
    *,
    validation_samples: int,
    progress: Progress | None = None,
) -> tuple[dict[str, Any], dict[str, bytes]]:
    """The manifest (not yet numbered) and the files of one artefact; CompileFailure on a failed compile."""
    from services.explicit import solve  # the compiler core; imported here so workers pay for it once

    prepared = prepare(name, kind_name, spec)
    built, limits = prepared.built, prepared.spec.limits
    settings = SolverSettings(max_regions=limits.max_regions, time_limit=limits.time_limit)
    created = datetime.datetime.now(datetime.UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")

    def report(regions: int, *_queued: int) -> None:
        if progress is not None:
            progress(int(regions))

    started = time.perf_counter()
    try:
        law = solve(built.problem, outputs=built.outputs, settings=settings, progress=report)
        partition_seconds = time.perf_counter() - started
        depth = law.depth  # the search tree is built on first use: build it here, inside the timing
    except Exception as exc:  # every failure becomes a message, never a traceback across processes
        raise CompileFailure(_failure_message(exc)) from None
    synthesis_seconds = time.perf_counter() - started
    started = time.perf_counter()
    try:
        validation = validate_law(law, built, validation_samples)
        with tempfile.TemporaryDirectory(prefix="empc-c-") as folder:
            law.export_c(folder, name=C_BASENAME)
            c_source = (pathlib.Path(folder) / C_SOURCE).read_bytes()
            c_header = (pathlib.Path(folder) / C_HEADER).read_bytes()
    except Exception as exc:
        raise CompileFailure(_failure_message(exc)) from None
    validation_seconds = time.perf_counter() - started

    problem = built.problem
    domain = {
        "names": list(built.parameter_names),
        "theta_min": problem.theta_min.tolist(),
        "theta_max": problem.theta_max.tolist(),
        "extra_constraints": int(problem.A_theta.shape[0]),
    }
    runtime = {
        "kind": prepared.kind.name,
        "law": LAW_FILE,
        "c_entry_point": f"{C_BASENAME}_evaluate",
        "parameters": domain,
        "outputs": list(built.output_names),
        **built.runtime,
    }
    law_dict = law.to_dict()
    # The law file carries the solver's wall time, which differs run to run; the artefact keeps timing
    # in manifest.build only, so law.json stays a pure function of the spec.
    law_dict["seconds"] = 0.0
    files = {
        LAW_FILE: canonical_json(law_dict) + b"\n",
        RUNTIME_FILE: pretty_json(runtime),
        C_SOURCE: c_source,
        C_HEADER: c_header,
    }
    assert set(files) == set(ARTEFACT_FILES)
    manifest = make_manifest(
        name=name,
        kind=prepared.kind.name,
        spec=prepared.spec_json,
        solver={
            "name": "services.explicit",
            "version": solver_version(),
            "settings": {"max_regions": settings.max_regions, "time_limit": settings.time_limit},
        },
        counts={"n_regions": int(law.n_regions), "n_laws": int(law.n_laws), "depth": int(depth)},
        stats={
            "tree_nodes": int(law.tree.n_nodes),
            "tree_bytes": int(law.tree.nbytes),
            "n_parameters": int(problem.ntheta),
            "n_outputs": len(built.output_names),
            "parameter_domain": domain,
            "validation": validation,
        },
        files=files,
        build={
            "created": created,
            "compiler_sha256": compiler_fingerprint(),
            "synthesis_seconds": round(synthesis_seconds, 3),
            "partition_seconds": round(partition_seconds, 3),
            "tree_seconds": round(synthesis_seconds - partition_seconds, 3),
            "validation_seconds": round(validation_seconds, 3),
        },
    )
    return manifest, files
