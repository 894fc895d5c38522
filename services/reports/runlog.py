"""A simulated run as an MCAP session: the channels of a live session, and back.

Written with the logger's :class:`~services.logger.McapSessionWriter` and the bus models and codec, so
an offline run and a live session (emulator + runtime + logger) hold the same topics, schemas and
message bytes (shared/DESIGN.md, "Bus and logs"):

- ``empc/drives/<drive>/measurement``: one :class:`~services.bus.Measurement` per speed period k (seq k);
- ``empc/drives/<drive>/command``: the controller's answer to measurement k (seq k);
- ``empc/drives/<drive>/truth``: the drive's internal signals over period k, one entry per current step.

The run configuration (scenario, controller, drive, oracle result) is the session metadata record
``empc.session``, key ``config``, as JSON. log_time and stamp are the session's wall-clock start plus
the drive time, so a viewer shows the run on its own time axis.
"""

from __future__ import annotations

import json
import os
import pathlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from mcap.reader import make_reader

from services.bus import Channel, Command, Measurement, Status, Truth, drive_key
from services.control.simulation import SimulationResult
from services.logger import McapSessionReader, McapSessionWriter

#: Drive id of offline runs on the bus topics.
SIM_DRIVE = "sim"
#: The metadata record and key that carry the run configuration.
SESSION_METADATA = "empc.session"
CONFIG_KEY = "config"
NS_PER_S = 1_000_000_000


def _truth(seq: int, result: SimulationResult, sl: slice, stamp: int) -> Truth:
    return Truth(
        seq=seq, stamp=stamp, t=result.truth_t[sl].tolist(), theta_e=result.truth_theta_e[sl].tolist(),
        omega_m=result.truth_omega_m[sl].tolist(), tau_m=result.truth_tau_m[sl].tolist(),
        i_abc=[tuple(row) for row in result.truth_i_abc[sl].tolist()],
        i_dq=[tuple(row) for row in result.truth_i_dq[sl].tolist()],
    )


def write_run(
    path: str | os.PathLike[str],
    result: SimulationResult,
    controller_label: str,
    config: dict | None = None,
    drive: str = SIM_DRIVE,
    progress: Callable[[int, int], None] | None = None,
) -> pathlib.Path:
    """Write ``result`` as an MCAP session at ``path``; ``config`` (default result.config) is its metadata."""
    path = pathlib.Path(path)
    n = len(result.t)
    n_c = len(result.truth_t) // n
    topics = {ch: drive_key(drive, ch) for ch in (Channel.MEASUREMENT, Channel.COMMAND, Channel.TRUTH)}
    metadata = {CONFIG_KEY: json.dumps(result.config if config is None else config)}
    start = time.time_ns()
    every = max(1, n // 100)
    with McapSessionWriter(path, metadata=metadata) as writer:
        for k in range(n):
            stamp = start + int(round(result.t[k] * NS_PER_S))
            measurement = Measurement(
                seq=k, stamp=stamp, t=float(result.t[k]), theta_e=float(result.theta_e[k]),
                omega_m=float(result.omega_m[k]), i_dq=(float(result.i_d[k]), float(result.i_q[k])),
            )
            command = Command(
                seq=k, stamp=stamp, t=float(result.t[k]), measurement_seq=k, i_q_ref=float(result.i_q_ref[k]),
                omega_ref=float(result.omega_ref[k]), controller=controller_label,
            )
            writer.write(topics[Channel.MEASUREMENT], measurement, log_time=stamp)
            writer.write(topics[Channel.COMMAND], command, log_time=stamp)
            writer.write(topics[Channel.TRUTH], _truth(k, result, slice(k * n_c, (k + 1) * n_c), stamp),
                         log_time=stamp)
            if progress is not None and (k + 1) % every == 0:
                progress(k + 1, n)
    return path


@dataclass(frozen=True)
class LoggedRun:
    """A run read back from MCAP: the arrays of a SimulationResult, the config, and the file.

    ``messages`` counts the messages recorded per channel (before matching by seq); ``statuses`` holds
    each node's last status (a live session's counters and latencies; none in an offline run).
    """

    path: pathlib.Path
    result: SimulationResult
    controller_label: str
    messages: dict[Channel, int] = field(default_factory=dict)
    statuses: dict[str, Status] = field(default_factory=dict)


def read_config(path: str | os.PathLike[str]) -> dict:
    """The run configuration stored in the session metadata ({} for a session without one)."""
    with open(path, "rb") as stream:
        for record in make_reader(stream).iter_metadata():
            if record.name == SESSION_METADATA and CONFIG_KEY in record.metadata:
                return json.loads(record.metadata[CONFIG_KEY])
    return {}


def read_run(path: str | os.PathLike[str], drive: str | None = None) -> LoggedRun:
    """Rebuild the SimulationResult of a session (offline or live) of one drive from its three channels.

    Commands are matched to measurements by ``measurement_seq``; a period without a command (a live
    session that lost it) keeps NaN there.
    """
    path = pathlib.Path(path)
    reader = McapSessionReader(path)
    meas: dict[int, Measurement] = {}
    cmds: dict[int, Command] = {}
    truths: dict[int, Truth] = {}
    statuses: dict[str, Status] = {}
    counts = dict.fromkeys((Channel.MEASUREMENT, Channel.COMMAND, Channel.TRUTH), 0)
    for logged in reader.messages():
        parts = logged.topic.split("/")
        if drive is not None and (len(parts) < 3 or parts[2] != drive):
            continue
        message = logged.message
        if isinstance(message, Measurement):
            meas[message.seq] = message
            counts[Channel.MEASUREMENT] += 1
        elif isinstance(message, Command):
            cmds[message.measurement_seq] = message
            counts[Channel.COMMAND] += 1
        elif isinstance(message, Truth):
            truths[message.seq] = message
            counts[Channel.TRUTH] += 1
        elif isinstance(message, Status):
            statuses[message.node] = message
    if not meas:
        raise ValueError(f"{path}: no measurement messages" + (f" of drive {drive!r}" if drive else ""))
    seqs = sorted(meas)
    m = [meas[s] for s in seqs]
    nan = float("nan")
    i_q_ref = np.array([cmds[s].i_q_ref if s in cmds else nan for s in seqs])
    omega_ref = np.array([cmds[s].omega_ref if s in cmds else nan for s in seqs])
    batches = [truths[s] for s in seqs if s in truths]

    def cat(field: str) -> np.ndarray:
        return np.array([v for b in batches for v in getattr(b, field)], dtype=float)

    label = next((c.controller for c in cmds.values()), "")
    result = SimulationResult(
        t=np.array([x.t for x in m]), omega_ref=omega_ref, omega_m=np.array([x.omega_m for x in m]),
        theta_e=np.array([x.theta_e for x in m]), i_d=np.array([x.i_dq[0] for x in m]),
        i_q=np.array([x.i_dq[1] for x in m]), i_q_ref=i_q_ref,
        truth_t=cat("t"), truth_theta_e=cat("theta_e"), truth_omega_m=cat("omega_m"),
        truth_tau_m=cat("tau_m"),
        truth_i_abc=cat("i_abc").reshape(-1, 3), truth_i_dq=cat("i_dq").reshape(-1, 2),
        config=read_config(path),
    )
    return LoggedRun(path, result, label, counts, statuses)
