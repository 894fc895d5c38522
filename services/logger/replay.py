"""Replay of a logged session.

- :func:`load_sessions` splits a session into one :class:`DriveSession` per drive.
- :func:`replay` runs a controller over the logged measurements of a drive and compares its
  output with the logged commands: the regression check of a new version against a real session.
- :func:`publish` puts the logged messages back on the bus at their original pace, for dashboards.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import zenoh

from services.bus import Channel, Command, DriveKey, Measurement, Status, Truth, parse_key
from services.logger._settings import PUBLISH_MATCH_POLL_S, PUBLISH_MATCH_TIMEOUT_S, REPLAY_TOLERANCE_A
from services.logger.reader import McapSessionReader

Files = str | os.PathLike[str] | Iterable[str | os.PathLike[str]]


class _Answer(Protocol):
    i_q_ref: float
    saturated: bool
    safe: bool


class ReplayableController(Protocol):
    """What :func:`replay` runs: a loaded controller version (services.runtime.controller)."""

    label: str

    def answer(self, m: Measurement, omega_ref: float) -> _Answer: ...


class _Progress(Protocol):
    def update(self, done: float, total: float | None = None, note: str = "") -> None: ...


@dataclass
class DriveSession:
    """Everything logged for one drive, each channel in log order."""

    drive: str
    measurements: list[Measurement] = field(default_factory=list)
    commands: list[Command] = field(default_factory=list)
    statuses: list[Status] = field(default_factory=list)
    truth: list[Truth] = field(default_factory=list)

    def last_status(self, node: str) -> Status | None:
        """The last status message of ``node`` ("runtime", "emulator", ...), if any."""
        return next((s for s in reversed(self.statuses) if s.node == node), None)

    def truth_arrays(self) -> dict[str, np.ndarray]:
        """The truth batches joined: t, theta_e, omega_m, tau_m of shape (n,), i_abc (n, 3), i_dq (n, 2)."""
        def joined(name: str, width: int | None = None) -> np.ndarray:
            values = [v for batch in self.truth for v in getattr(batch, name)]
            shape = (len(values),) if width is None else (len(values), width)
            return np.array(values, dtype=float).reshape(shape)

        return {"t": joined("t"), "theta_e": joined("theta_e"), "omega_m": joined("omega_m"),
                "tau_m": joined("tau_m"), "i_abc": joined("i_abc", 3), "i_dq": joined("i_dq", 2)}


def load_sessions(files: Files) -> dict[str, DriveSession]:
    """One :class:`DriveSession` per drive of the session in ``files`` (rotated files in order)."""
    sessions: dict[str, DriveSession] = {}
    lists = {Channel.MEASUREMENT: "measurements", Channel.COMMAND: "commands",
             Channel.STATUS: "statuses", Channel.TRUTH: "truth"}
    for logged in McapSessionReader(files).messages():
        key = parse_key(logged.topic)
        if isinstance(key, DriveKey):
            session = sessions.setdefault(key.drive, DriveSession(key.drive))
            getattr(session, lists[key.channel]).append(logged.message)
    return sessions


def one_drive(sessions: dict[str, DriveSession], drive: str | None = None) -> DriveSession:
    """The session of ``drive``, or of the only drive when None; a clear error otherwise."""
    if drive is None:
        if len(sessions) != 1:
            held = sorted(sessions) or "none"
            raise ValueError(f"the session holds drives {held}: choose one with --drive")
        return next(iter(sessions.values()))
    if drive not in sessions:
        raise ValueError(f"no drive {drive!r} in the session (it holds {sorted(sessions) or 'none'})")
    return sessions[drive]


def logged_controller(session: DriveSession) -> str:
    """The NAME@VERSION that answered most of the logged commands."""
    versions = Counter(c.controller for c in session.commands if not c.safe)
    if not versions:
        raise ValueError(f"drive {session.drive}: no logged command names a controller; give --controller")
    return versions.most_common(1)[0][0]


@dataclass(frozen=True)
class ReplayReport:
    """How a re-run controller's commands differ from the logged ones, period by period.

    Attributes
    ----------
    compared: periods with a logged command to compare with.
    unanswered: logged measurements without a logged command (lost, or never answered).
    duplicates: repeated measurements, skipped as the runtime skips them.
    max_abs_diff, rms_diff: |Δi_q_ref| over the compared periods (A).
    diverged: compared periods with |Δi_q_ref| > tolerance; first_divergence_t the t of the first (s).
    flag_mismatches: compared periods where the safe or saturated flag differs from the log.
    """

    drive: str
    controller: str
    logged_controllers: list[str]
    compared: int
    unanswered: int
    duplicates: int
    max_abs_diff: float
    rms_diff: float
    tolerance: float
    diverged: int
    first_divergence_t: float | None
    flag_mismatches: int

    @property
    def matches(self) -> bool:
        return self.compared > 0 and self.diverged == 0 and self.flag_mismatches == 0

    def lines(self) -> list[str]:
        """The report for a person."""
        verdict = "matches the log" if self.matches else f"differs from the log in {self.diverged} periods"
        first = "" if self.first_divergence_t is None else f", first at t = {self.first_divergence_t:.6f} s"
        return [
            f"replay of drive {self.drive}: {self.controller} against logged "
            f"{', '.join(self.logged_controllers) or 'nothing'}: {verdict}{first}",
            f"  compared periods   {self.compared}",
            f"  max |Δi_q_ref|     {self.max_abs_diff:.3g} A (tolerance {self.tolerance:g} A)",
            f"  rms Δi_q_ref       {self.rms_diff:.3g} A",
            f"  flag mismatches    {self.flag_mismatches} (safe or saturated differs)",
            f"  unanswered         {self.unanswered} measurements without a logged command",
            f"  duplicates         {self.duplicates} repeated measurements skipped",
        ]


def replay(
    session: DriveSession,
    controller: ReplayableController,
    progress: Callable[[int, int], None] | None = None,
    tolerance: float = REPLAY_TOLERANCE_A,
) -> ReplayReport:
    """Run ``controller`` (freshly loaded) over the logged measurements of ``session``.

    Each period takes the speed reference of the logged command; a measurement without a logged
    command still goes to the controller, with the last known reference, so its state follows
    the original runtime's.
    """
    logged = {}
    for command in session.commands:
        logged.setdefault(command.measurement_seq, command)
    seen: set[int] = set()
    omega_ref = 0.0
    compared = unanswered = duplicates = diverged = mismatches = 0
    max_abs = sum_sq = 0.0
    first_divergence_t = None
    total = len(session.measurements)
    for index, measurement in enumerate(session.measurements):
        if progress is not None and index % 1000 == 0:
            progress(index, total)
        if measurement.seq in seen:
            duplicates += 1
            continue
        seen.add(measurement.seq)
        command = logged.get(measurement.seq)
        if command is not None:
            omega_ref = command.omega_ref
        answer = controller.answer(measurement, omega_ref)
        if command is None:
            unanswered += 1
            continue
        compared += 1
        difference = abs(answer.i_q_ref - command.i_q_ref)
        if math.isnan(difference):
            difference = math.inf
        max_abs = max(max_abs, difference)
        sum_sq += difference * difference
        mismatches += (answer.safe != command.safe) or (answer.saturated != command.saturated)
        if difference > tolerance:
            diverged += 1
            if first_divergence_t is None:
                first_divergence_t = measurement.t
    if progress is not None:
        progress(total, total)
    return ReplayReport(
        drive=session.drive, controller=controller.label,
        logged_controllers=sorted({c.controller for c in session.commands}),
        compared=compared, unanswered=unanswered, duplicates=duplicates, max_abs_diff=max_abs,
        rms_diff=math.sqrt(sum_sq / compared) if compared else 0.0, tolerance=tolerance,
        diverged=diverged, first_divergence_t=first_divergence_t, flag_mismatches=mismatches,
    )


def publish(
    files: Files,
    session: zenoh.Session,
    speed: float = 1.0,
    progress: _Progress | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Put every logged message back on its topic, verbatim, ``speed`` times as fast as recorded.

    It first waits up to ``PUBLISH_MATCH_TIMEOUT_S`` for a subscriber to appear. Returns how many
    were published (fewer than logged when ``stop`` is set on the way).
    """
    if speed <= 0:
        raise ValueError(f"speed must be positive, got {speed}")
    reader = McapSessionReader(files)
    counts = reader.topic_counts()
    total = sum(counts.values())
    publishers = {topic: session.declare_publisher(topic) for topic in counts}
    # Give the subscribers a moment to be discovered, or the first messages would go nowhere.
    deadline = time.monotonic() + PUBLISH_MATCH_TIMEOUT_S
    while not any(p.matching_status.matching for p in publishers.values()) and time.monotonic() < deadline:
        time.sleep(PUBLISH_MATCH_POLL_S)
    started = first = None
    count = 0
    for topic, log_time, data in reader.records():
        if stop is not None and stop.is_set():
            break
        if first is None:
            started, first = time.perf_counter(), log_time
        delay = started + (log_time - first) / 1e9 / speed - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        publishers[topic].put(data)
        count += 1
        if progress is not None:
            progress.update(count, total)
    return count
