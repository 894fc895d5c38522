"""Every constant and default of the synthesis service, in one place.

The service reads its settings from the environment (``ServiceSettings.from_env``)
or from the ``empc serve synthesis`` options; nothing else in the package reads
environment variables.
"""

from __future__ import annotations

import os
import pathlib
from dataclasses import dataclass, replace

#: Root of the repository's shipped artefact store (``artefacts/`` beside ``services/``).
DEFAULT_STORE = pathlib.Path(__file__).resolve().parents[2] / "artefacts"
#: Format tag written into every manifest; bump it when the artefact layout changes.
ARTEFACT_FORMAT = "empc-artefact/1"
#: Names of the files of a version, besides manifest.json.
LAW_FILE = "law.json"
RUNTIME_FILE = "runtime.json"
C_BASENAME = "controller"
C_SOURCE = "controller.c"
C_HEADER = "controller.h"
MANIFEST_FILE = "manifest.json"
ARTEFACT_FILES = (LAW_FILE, RUNTIME_FILE, C_SOURCE, C_HEADER)

#: Controller names: a lower-case slug, so a name is always one safe path component.
NAME_PATTERN = r"^[a-z0-9][a-z0-9._-]{0,63}$"
#: Largest accepted request body (bytes); an mp-QP of a few hundred rows fits easily.
MAX_BODY_BYTES = 2 * 1024 * 1024
#: Largest accepted matrix dimension in a raw ``mpqp`` spec (rows or columns).
MAX_MATRIX_DIM = 400

#: Parallel compile processes.  Two cores on the reference machine: one compiles, the API keeps one.
DEFAULT_WORKERS = 2
#: Address-space limit of each compile process (bytes), so one runaway compile fails with a
#: message instead of pushing the host into the OOM killer.
WORKER_MEMORY_LIMIT = 16 * 1024**3
#: Jobs allowed to wait for a worker before the service answers 429.
MAX_PENDING_JOBS = 64
#: Finished jobs kept in memory (and in the journal) for ``GET /v1/jobs/{id}``.
MAX_FINISHED_JOBS = 1000
#: How often the SSE stream looks at a job's progress (s).
SSE_POLL_SECONDS = 0.1
#: Longest an SSE stream stays open (s); a client reconnects for more.
SSE_MAX_SECONDS = 3600.0

#: Random parameters at which the explicit law is checked against piqp.
VALIDATION_SAMPLES = 200
#: Seed of those parameters, so the validation (and thus the manifest) is deterministic.
VALIDATION_SEED = 20230401
#: Significant digits kept of the worst validation error, so the manifest does not
#: depend on the last bits of a floating-point sum.
VALIDATION_DIGITS = 3

#: Default synthesis limits of a spec (a spec may lower or raise them).
DEFAULT_MAX_REGIONS = 20_000
DEFAULT_TIME_LIMIT = 300.0
#: Hard ceilings on what a spec may ask for, so one request cannot hold a worker for hours.
CEILING_MAX_REGIONS = 200_000
CEILING_TIME_LIMIT = 3600.0

#: Environment variables read by :meth:`ServiceSettings.from_env`.
ENV_TOKEN = "EMPC_API_TOKEN"
ENV_STORE = "EMPC_STORE"
ENV_READS_REQUIRE_TOKEN = "EMPC_READS_REQUIRE_TOKEN"
ENV_WORKERS = "EMPC_SYNTHESIS_WORKERS"
ENV_MAX_BODY = "EMPC_MAX_BODY_BYTES"

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8600


def _truthy(value: str | None) -> bool:
    return (value or "").strip().lower() in {"1", "true", "yes", "on"}


@dataclass(frozen=True)
class ServiceSettings:
    """Configuration of one synthesis-service process.

    Attributes
    ----------
    store: root folder of the artefact store (also holds the job journal).
    api_token: when set, mutating endpoints require ``Authorization: Bearer <token>``.
    reads_require_token: when true (and a token is set), reads require it too.
    workers: compile processes in the pool.
    max_body_bytes: larger request bodies get 413.
    validation_samples: random parameters checked against piqp per compile.
    """

    store: pathlib.Path = DEFAULT_STORE
    api_token: str | None = None
    reads_require_token: bool = False
    workers: int = DEFAULT_WORKERS
    max_body_bytes: int = MAX_BODY_BYTES
    validation_samples: int = VALIDATION_SAMPLES

    @classmethod
    def from_env(cls, **overrides: object) -> ServiceSettings:
        """Settings from ``EMPC_*`` variables; keyword arguments that are not None win."""
        env = os.environ
        settings = cls(
            store=pathlib.Path(env.get(ENV_STORE, str(DEFAULT_STORE))),
            api_token=env.get(ENV_TOKEN) or None,
            reads_require_token=_truthy(env.get(ENV_READS_REQUIRE_TOKEN)),
            workers=int(env.get(ENV_WORKERS, DEFAULT_WORKERS)),
            max_body_bytes=int(env.get(ENV_MAX_BODY, MAX_BODY_BYTES)),
        )
        given = {key: value for key, value in overrides.items() if value is not None}
        if "store" in given:
            given["store"] = pathlib.Path(given["store"])  # type: ignore[arg-type]
        return replace(settings, **given)  # type: ignore[arg-type]
