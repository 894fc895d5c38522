"""Request and response bodies of the HTTP API, and the manifest's schema (schemas/artefact/)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from ._settings import NAME_PATTERN


class ControllerRequest(BaseModel):
    """``POST /v1/controllers``: a named spec of one kind (``GET /v1/kinds`` lists them and their schemas)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "name": "tiny",
                    "kind": "mpqp",
                    "spec": {
                        "H": [[1.0]],
                        "f": [0.0],
                        "F": [[1.0]],
                        "A": [[1.0], [-1.0]],
                        "b": [1.0, 1.0],
                        "B": [[0.0], [0.0]],
                        "theta_min": [-2.0],
                        "theta_max": [2.0],
                    },
                }
            ]
        },
    )

    name: str = Field(pattern=NAME_PATTERN, description="Controller name: a lower-case slug.")
    kind: str = Field(min_length=1, max_length=64, description="A kind from GET /v1/kinds.")
    spec: dict[str, Any] = Field(
        default_factory=dict, description="The spec; its schema depends on the kind."
    )


class JobLinks(BaseModel):
    self: str
    events: str
    artefact: str | None = None


class JobView(BaseModel):
    """A compile job.  ``progress`` counts the critical regions found so far."""

    job: str = Field(description="The job id.")
    state: str = Field(description="queued, running, succeeded or failed.")
    progress: int = Field(description="Critical regions found so far.")
    error: str | None = Field(None, description="Why the job failed, and what to change.")
    name: str
    kind: str
    version: int | None = Field(None, description="On success, the artefact version.")
    reused: bool = Field(
        False, description="True when an identical spec was already stored and nothing was compiled."
    )
    spec_sha256: str
    created: str
    started: str | None = None
    finished: str | None = None
    links: JobLinks


class FileEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")

    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    bytes: int = Field(ge=0)


class Validation(BaseModel):
    """The law against the online QP at random parameters."""

    model_config = ConfigDict(extra="forbid")

    reference: str
    samples: int
    seed: int
    compared: int = Field(description="Samples where both the law and the QP are feasible.")
    worst_abs_error: float = Field(
        description="Largest |law − QP| of the applied outputs, over the compared samples."
    )
    uncovered: int = Field(description="Samples where the QP is feasible but the law answers none.")
    extrapolated: int = Field(description="Samples where the law answers but the QP is infeasible.")


class ParameterDomain(BaseModel):
    model_config = ConfigDict(extra="forbid")

    names: list[str]
    theta_min: list[float]
    theta_max: list[float]
    extra_constraints: int


class Stats(BaseModel):
    model_config = ConfigDict(extra="forbid")

    tree_nodes: int
    tree_bytes: int
    n_parameters: int
    n_outputs: int
    parameter_domain: ParameterDomain
    validation: Validation


class SolverInfo(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str
    version: str
    settings: dict[str, float]


class BuildInfo(BaseModel):
    """What differs between two compiles of one spec; outside ``content_sha256``."""

    model_config = ConfigDict(extra="forbid")

    created: str = Field(description="UTC time the version was compiled (ISO 8601).")
    compiler_sha256: str = Field(description="sha256 of the source of the compiler, builders and kinds.")
    synthesis_seconds: float = Field(description="Partition and search tree (s).")
    partition_seconds: float = Field(description="The exploration of the critical regions (s).")
    tree_seconds: float = Field(description="The search tree over them (s).")
    validation_seconds: float = Field(description="Validation against piqp and C export (s).")


class Manifest(BaseModel):
    """``manifest.json`` of an artefact version (see services/synthesis/artefact.py for what is content)."""

    model_config = ConfigDict(extra="forbid")

    format: str
    name: str
    version: int
    kind: str
    spec: dict[str, Any]
    spec_sha256: str
    solver: SolverInfo
    n_regions: int
    n_laws: int
    depth: int
    stats: Stats
    files: dict[str, FileEntry]
    content_sha256: str
    build: BuildInfo


class ControllerSummary(BaseModel):
    name: str
    versions: list[int]
    latest: int


class ControllerList(BaseModel):
    controllers: list[ControllerSummary]


class KindInfo(BaseModel):
    name: str
    summary: str
    spec_schema: dict[str, Any] = Field(description="JSON Schema of the kind's spec.")


class KindList(BaseModel):
    kinds: list[KindInfo]


class Health(BaseModel):
    status: str


class ErrorBody(BaseModel):
    detail: str
