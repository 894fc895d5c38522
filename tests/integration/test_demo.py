"""``empc demo`` end to end (a short run), then ``empc replay`` of the session it wrote."""

from __future__ import annotations

import json
import subprocess
import sys

from services.logger import McapSessionReader
from services.runtime.process import REPO_ROOT

#: 1 s of drive time: the scenario's instants scale with it (load over [0.7, 0.9) s).
DURATION_S = 1.0
PERIODS = 2000
TIMEOUT_S = 300.0


def test_demo_writes_the_session_and_the_report_and_replay_matches(loop_store, tmp_path) -> None:
    store, labels = loop_store
    out = tmp_path / "demo"
    demo = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "demo",
            "--out",
            str(out),
            "--controller",
            labels[0],
            "--store",
            str(store),
            "--duration",
            str(DURATION_S),
        ],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-3000:]
    assert f"demo: session  {out / 'session.mcap'}" in demo.stdout
    for name in ("session.mcap", "report.md", "metrics.json", "speed.png", "load_step.png", "torque.png"):
        assert (out / name).stat().st_size > 0, name
    report = json.loads((out / "metrics.json").read_text())
    assert report["session"]["measurements"] == report["session"]["commands"] == PERIODS
    assert report["session"]["truth_batches"] == PERIODS
    assert set(report["metrics"]) == {labels[0], "PI (offline)"}
    assert report["loop"]["emulator"]["misses"] == 0
    counts = McapSessionReader(out / "session.mcap").topic_counts()
    assert counts["empc/drives/demo/measurement"] == PERIODS

    replay = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "replay",
            str(out / "session.mcap"),
            "--store",
            str(store),
            "--json",
        ],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert replay.returncode == 0, replay.stderr[-2000:]
    result = json.loads(replay.stdout)
    assert result["compared"] == PERIODS and result["diverged"] == 0 and result["max_abs_diff"] == 0.0

    other = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "replay",
            str(out / "session.mcap"),
            "--store",
            str(store),
            "--controller",
            labels[1],
            "--json",
        ],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert other.returncode == 0, other.stderr[-2000:]
    assert json.loads(other.stdout)["diverged"] > 0  # another version's commands differ, and replay says so
