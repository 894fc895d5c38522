"""Replay: a controller re-run over a session written from a real closed-loop run, and --publish."""

from __future__ import annotations

import time
from dataclasses import dataclass

import pytest
import zenoh

from services.bus import Command, Measurement, Status, Truth, drive_key, peer_config
from services.control.base import SpeedSample
from services.control.pi import PISpeedController
from services.control.simulation import run_scenario
from services.logger import McapSessionWriter
from services.logger.replay import load_sessions, logged_controller, one_drive, publish, replay
from services.plants import PMSMDrive
from tests.bus.processes import free_port, wait_for

DRIVE = "d1"
PERIODS_S = 0.1
SPEED_RPM = 20.0
LOST_COMMANDS = {7, 50, 51}
DUPLICATED_MEASUREMENT = 20
#: Bounds (s) of the waits on the listener child.
START_TIMEOUT_S = 20.0
RUN_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class _Answer:
    i_q_ref: float
    saturated: bool = False
    safe: bool = False


class _PI:
    """The PI baseline of services.control, in the shape replay runs (label, answer)."""

    def __init__(self, label: str, cutoff_hz: float | None = None) -> None:
        self.label = label
        self.pi = PISpeedController(cutoff_hz=cutoff_hz)

    def answer(self, m: Measurement, omega_ref: float) -> _Answer:
        return _Answer(self.pi.update(SpeedSample(m.t, m.theta_e, m.omega_m, *m.i_dq), omega_ref))


@pytest.fixture(scope="module")
def session_file(tmp_path_factory):
    """Paper A's PI loop on the drive emulator, written as the runtime and emulator would log it.

    A small step keeps the PI off its current limit, where any tuning would give the same command.
    """
    result = run_scenario(PISpeedController(), PMSMDrive(seed=3), speed_rpm=SPEED_RPM, duration=PERIODS_S)
    path = tmp_path_factory.mktemp("replay") / "session.mcap"
    with McapSessionWriter(path) as writer:
        for k in range(len(result.t)):
            measurement = Measurement(seq=k, t=result.t[k], theta_e=result.theta_e[k],
                                      omega_m=result.omega_m[k], i_dq=(result.i_d[k], result.i_q[k]))
            for _ in range(2 if k == DUPLICATED_MEASUREMENT else 1):
                writer.write(drive_key(DRIVE, "measurement"), measurement)
            if k not in LOST_COMMANDS:
                writer.write(drive_key(DRIVE, "command"), Command(
                    seq=k, t=result.t[k], measurement_seq=k, i_q_ref=result.i_q_ref[k],
                    omega_ref=result.omega_ref[k], controller="pi@baseline"))
        writer.write(drive_key(DRIVE, "truth"), Truth(seq=0, t=[0.0], theta_e=[0.0], omega_m=[0.0],
                                                     tau_m=[0.0], i_abc=[(0.0, 0.0, 0.0)], i_dq=[(0.0, 0.0)]))
        writer.write(drive_key(DRIVE, "status"), Status(seq=0, node="runtime", state="ok", controller="pi@1"))
    return path, len(result.t)


def test_the_logged_controller_reproduces_the_log_exactly(session_file):
    path, periods = session_file
    session = one_drive(load_sessions(str(path)))
    assert logged_controller(session) == "pi@baseline"
    assert session.last_status("runtime").controller == "pi@1" and session.last_status("emulator") is None
    assert session.truth_arrays()["i_abc"].shape == (1, 3)
    report = replay(session, _PI("pi@baseline"))
    assert report.matches and report.max_abs_diff == 0.0
    assert report.compared == periods - len(LOST_COMMANDS)
    assert report.unanswered == len(LOST_COMMANDS) and report.duplicates == 1
    assert "matches the log" in report.lines()[0]


def test_another_tuning_is_caught(session_file):
    path, _ = session_file
    report = replay(one_drive(load_sessions([path]), DRIVE), _PI("pi@faster", cutoff_hz=250.0))
    assert not report.matches
    assert report.diverged > 0 and report.first_divergence_t is not None and report.max_abs_diff > 1e-3
    assert "differs from the log" in report.lines()[0]


def test_an_unknown_drive_is_a_clear_error(session_file):
    path, _ = session_file
    with pytest.raises(ValueError, match="no drive 'd9'"):
        one_drive(load_sessions(path), "d9")


def test_publish_keeps_the_original_pace(processes, tmp_path):
    path, count, spacing = tmp_path / "short.mcap", 30, 0.02
    with McapSessionWriter(path) as writer:
        for k in range(count):
            writer.write(drive_key(DRIVE, "measurement"),
                         Measurement(seq=k, t=k * spacing, theta_e=0.0, omega_m=0.0, i_dq=(0.0, 0.0)),
                         log_time=int(k * spacing * 1e9))
    port = free_port()
    listener = processes.python("tests/bus/peer_node.py", "listen", DRIVE, str(count), str(RUN_TIMEOUT_S),
                                env={"EMPC_ZENOH_PORT": str(port)}, name="listener")
    wait_for(lambda: "ready" in processes.output(listener), START_TIMEOUT_S, "the listener")
    with zenoh.open(peer_config(port)) as session:
        started = time.perf_counter()
        assert publish(str(path), session, speed=1.0) == count
        elapsed = time.perf_counter() - started
    assert listener.wait(timeout=RUN_TIMEOUT_S) == 0, processes.errors(listener)
    seqs = [int(line.split()[1]) for line in processes.output(listener).splitlines()[1:]]
    assert seqs == list(range(count))
    assert elapsed >= (count - 1) * spacing * 0.95
