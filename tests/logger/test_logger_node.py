"""The logger node in its own process, recording a publisher in another one over loopback Zenoh."""

from __future__ import annotations

import os
import signal

import pytest

from services.bus import drive_key
from services.logger import McapSessionReader
from tests.bus.processes import free_port, wait_for

TOPIC = drive_key("d1", "measurement")
#: Bounds (s) of the waits on children.
START_TIMEOUT_S = 20.0
RUN_TIMEOUT_S = 60.0


def _start_logger(processes, out, port, *options):
    logger = processes.python("-m", "services.logger", "serve", "logger", "--out", str(out),
                              "--zenoh-port", str(port), *options, name="logger")
    wait_for(lambda: "recording" in processes.output(logger), START_TIMEOUT_S, "the logger to subscribe")
    return logger


def _publish(processes, port, count, period, skip_every=0):
    return processes.python("tests/bus/peer_node.py", "publish", "d1", str(count), str(period),
                            str(skip_every), env={"EMPC_ZENOH_PORT": str(port)}, name="publisher")


def _stop(processes, logger):
    logger.send_signal(signal.SIGTERM)
    assert logger.wait(timeout=RUN_TIMEOUT_S) == 0, processes.errors(logger)


def test_a_live_session_is_recorded_with_its_gaps(processes, tmp_path):
    port, out = free_port(), tmp_path / "session.mcap"
    logger = _start_logger(processes, out, port, "--flush-s", "0.2")
    publisher = _publish(processes, port, count=400, period=0.002, skip_every=10)
    assert publisher.wait(timeout=RUN_TIMEOUT_S) == 0, processes.errors(publisher)
    _stop(processes, logger)
    published = [seq for seq in range(400) if seq % 10 != 9]
    reader = McapSessionReader(out)
    assert [m.message.seq for m in reader.messages()] == published
    # Seq 399, the last one left out, has no successor to reveal it.
    assert reader.recorded_gaps()[TOPIC] == {"received": 360, "gaps": 39, "missing": 39, "duplicates": 0,
                                             "restarts": 0}
    report = processes.output(logger)
    assert "39 missing" in report and TOPIC in report


def test_time_rotation_splits_a_live_session(processes, tmp_path):
    port, out = free_port(), tmp_path / "session.mcap"
    logger = _start_logger(processes, out, port, "--rotate-s", "0.4")
    publisher = _publish(processes, port, count=300, period=0.005)
    assert publisher.wait(timeout=RUN_TIMEOUT_S) == 0, processes.errors(publisher)
    _stop(processes, logger)
    paths = sorted(tmp_path.glob("session-*.mcap"))
    assert len(paths) >= 2
    assert [m.message.seq for m in McapSessionReader(paths).messages()] == list(range(300))


def test_after_kill_9_the_complete_chunks_are_recovered(processes, tmp_path):
    port, broken = free_port(), tmp_path / "killed.mcap"
    logger = _start_logger(processes, broken, port, "--chunk-kb", "2", "--flush-s", "0.1")
    _publish(processes, port, count=1_000_000, period=0.0002)
    wait_for(lambda: broken.stat().st_size > 30_000, RUN_TIMEOUT_S, "the logger to write chunks")
    os.killpg(logger.pid, signal.SIGKILL)
    logger.wait(timeout=RUN_TIMEOUT_S)
    with pytest.raises(ValueError):
        McapSessionReader(broken).topic_counts()  # no summary: the writer never finished

    out = tmp_path / "recovered.mcap"
    recover = processes.python("-m", "services.logger", "mcap", "recover", str(broken), str(out),
                               name="recover")
    assert recover.wait(timeout=RUN_TIMEOUT_S) == 0, processes.errors(recover)
    assert "trailing bytes dropped" in processes.output(recover)
    seqs = [m.message.seq for m in McapSessionReader(out).messages()]
    assert len(seqs) > 100
    assert seqs == list(range(len(seqs)))
