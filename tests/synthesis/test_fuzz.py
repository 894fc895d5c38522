"""Schemathesis against the real service: a few hundred generated requests, no 5xx, only documented codes."""

from __future__ import annotations

import pathlib
import subprocess
import sys

from .server import REPO_ROOT
from .test_api import TINY

#: Cases per operation; with the coverage phase this comes to a few hundred requests in all.
MAX_EXAMPLES = 30
FUZZ_TIMEOUT_S = 300
CHECKS = ",".join(
    (
        "not_a_server_error",
        "status_code_conformance",
        "content_type_conformance",
        "response_schema_conformance",
        "response_headers_conformance",
    )
)


def test_openapi_fuzz(server, tmp_path):
    with server.client() as client:  # one stored controller, so the browsing routes have something to find
        assert client.post("/v1/controllers", json=TINY).status_code == 202
    schemathesis = pathlib.Path(sys.executable).with_name("schemathesis")
    result = subprocess.run(
        [
            str(schemathesis),
            "run",
            f"{server.url}/openapi.json",
            "--checks",
            CHECKS,
            "--max-examples",
            str(MAX_EXAMPLES),
            "--seed",
            "4",
            "--no-shrink",
            "--workers",
            "1",
            "--phases",
            "examples,coverage,fuzzing",
            "--request-timeout",
            "20",
            "--report",
            "junit",
            "--report-dir",
            str(tmp_path),
        ],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=FUZZ_TIMEOUT_S,
    )
    assert result.returncode == 0, result.stdout[-8000:] + result.stderr[-2000:]
    generated = [line for line in result.stdout.splitlines() if "generated" in line]
    print(generated)
