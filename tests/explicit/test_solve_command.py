"""`empc solve` end to end: a JSON problem in, law file, C sources, plot and statistics out."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np

from services.explicit import ExplicitLaw

PROBLEM = {
    "H": [[2.0, 0.0], [0.0, 2.0]], "f": [0.0, 0.0], "F": [[-2.0, 0.0], [0.0, -2.0]],
    "A": [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], "b": [1.0, 1.0, 1.0, 1.0],
    "B": [[0.0, 0.0]] * 4, "theta_min": [-2.0, -2.0], "theta_max": [2.0, 2.0],
}


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.cli", *args], capture_output=True, text=True,
                          timeout=120)


def test_solve_writes_law_c_and_plot(tmp_path: pathlib.Path) -> None:
    problem = tmp_path / "problem.json"
    problem.write_text(json.dumps(PROBLEM))
    result = run_cli("solve", str(problem), "--law", str(tmp_path / "law.json"), "--export-c",
                     str(tmp_path / "c"), "--plot", str(tmp_path / "p.png"))
    assert result.returncode == 0, result.stderr
    stats = json.loads(result.stdout[result.stdout.index("{"):])
    assert stats["n_regions"] == 9 and stats["n_laws"] == 9
    law = ExplicitLaw.from_dict(json.loads((tmp_path / "law.json").read_text()))
    np.testing.assert_allclose(law([1.5, -0.25]), [1.0, -0.25])
    assert (tmp_path / "c" / "controller.c").stat().st_size > 0
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "regions" in result.stderr  # the progress line


def test_solve_reports_bad_input_without_traceback(tmp_path: pathlib.Path) -> None:
    problem = tmp_path / "problem.json"
    problem.write_text(json.dumps({**PROBLEM, "H": [[1.0, 0.0], [0.0, -1.0]]}))
    result = run_cli("solve", str(problem))
    assert result.returncode == 2
    assert "positive definite" in result.stderr and "Traceback" not in result.stderr
    problem.write_text(json.dumps({"H": [[1.0]], "typo": 1}))
    result = run_cli("solve", str(problem))
    assert result.returncode == 2 and "unknown fields ['typo']" in result.stderr
