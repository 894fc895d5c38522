"""Shared fixtures of the test suite."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED = REPO_ROOT.parent / "shared"
#: Bound on a script run by :func:`script_output` (s).
SCRIPT_TIMEOUT_S = 300


def script_output(script: str, disable_jit: bool) -> str:
    """What ``script`` prints in a fresh interpreter, with numba's JIT on or off (NUMBA_DISABLE_JIT):
    the two outputs of a bit-pattern script show whether the compiled code computes what its source does."""
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "NUMBA_DISABLE_JIT": "1" if disable_jit else "0"}
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=REPO_ROOT, env=env, capture_output=True, text=True,
        timeout=SCRIPT_TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.fixture(scope="session")
def repo_root() -> pathlib.Path:
    return REPO_ROOT
