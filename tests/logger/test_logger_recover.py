"""Recovery of files cut short, in-process (every cut offset) and through ``mcap recover``."""

from __future__ import annotations

import subprocess
import sys

from mcap.reader import make_reader

from services.bus import Measurement, drive_key
from services.logger import McapSessionReader, McapSessionWriter, recover
from tests.bus.processes import REPO_ROOT

TOPIC = drive_key("d1", "measurement")
COUNT = 3_000
#: Timeout (s) of a CLI child.
CLI_TIMEOUT_S = 60


def _session(tmp_path):
    path = tmp_path / "full.mcap"
    with McapSessionWriter(path, chunk_bytes=8_000) as writer:
        for seq in range(COUNT):
            writer.write(TOPIC, Measurement(seq=seq, t=seq * 1e-4, theta_e=0.0, omega_m=1.0, i_dq=(0.0, 0.0)))
    return path, path.read_bytes()


def test_every_cut_keeps_exactly_the_complete_chunks(tmp_path):
    path, data = _session(tmp_path)
    with path.open("rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    ends = sorted(c.chunk_start_offset + c.chunk_length for c in chunks)
    assert len(ends) > 5
    previous = 0
    recovered = {}
    cuts = sorted({*range(0, len(data), 4_999), *ends, *(e - 1 for e in ends), len(data) - 1})
    for cut in cuts:
        broken, out = tmp_path / "broken.mcap", tmp_path / "out.mcap"
        broken.write_bytes(data[:cut])
        report = recover(broken, out)
        seqs = [m.message.seq for m in McapSessionReader(out).messages()]
        complete_chunks = sum(1 for end in ends if end <= cut)
        assert seqs == list(range(len(seqs))), f"cut at {cut}: not a prefix"
        assert report.messages == len(seqs) >= previous
        assert (len(seqs) > 0) == (complete_chunks > 0), f"cut at {cut}"
        assert not report.complete
        previous = recovered[cut] = len(seqs)
    # Cutting one byte off the last chunk loses it, and only it.
    assert recovered[ends[-1] - 1] == recovered[ends[-2]] < recovered[ends[-1]] == COUNT


def test_a_complete_file_is_copied_whole(tmp_path):
    path, _ = _session(tmp_path)
    report = recover(path, tmp_path / "copy.mcap")
    assert report.complete and report.messages == COUNT and report.bytes_dropped == 0
    assert McapSessionReader(tmp_path / "copy.mcap").topic_counts() == {TOPIC: COUNT}


def test_recover_refuses_to_overwrite_its_input(tmp_path):
    path, _ = _session(tmp_path)
    try:
        recover(path, path)
    except ValueError as error:
        assert "not over it" in str(error)
    else:
        raise AssertionError("recover wrote over its input")


def test_the_cli_recovers_and_reports(tmp_path):
    path, data = _session(tmp_path)
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(data[: len(data) // 2])
    out = tmp_path / "out.mcap"
    result = subprocess.run(
        [sys.executable, "-m", "services.logger", "mcap", "recover", str(broken), str(out)],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=CLI_TIMEOUT_S,
    )
    assert result.returncode == 0, result.stderr
    assert "messages on 1 channels recovered" in result.stdout
    info = subprocess.run(
        [sys.executable, "-m", "services.logger", "mcap", "info", str(out)],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=CLI_TIMEOUT_S,
    )
    assert info.returncode == 0, info.stderr
    assert '"missing": 0' in info.stdout
