"""Faults of the closed loop, with real node processes on loopback Zenoh (issue 5, "Faults")."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import numpy as np

from services.bus import Measurement, drive_key, encode
from services.control.simulation import RAD_S_PER_RPM
from services.runtime.node import swap_key
from services.runtime.process import REPO_ROOT
from tests.integration.loop import DRIVE, Loop, wait_until

#: Commands the loop must have exchanged before a fault is injected.
WARM_UP_COMMANDS = 200
#: Bound of the waits for a state change (s).
STATE_TIMEOUT_S = 30.0
SPEED_RPM = 2000.0


def _emulator_states(loop: Loop) -> list[str]:
    return [s.state for s in loop.watch.status_of("emulator")]


def test_runtime_killed_goes_safe_within_two_periods_and_resumes_on_restart(loop: Loop, loop_store) -> None:
    _, labels = loop_store
    loop.runtime(labels[0], name="runtime-1")
    loop.emulator("--mode", "realtime")
    wait_until(lambda: len(loop.watch.commands) >= WARM_UP_COMMANDS, STATE_TIMEOUT_S, "the loop to run")
    # On a loaded machine a realtime loop may already miss two deadlines in a row now and then (and be
    # safe for a moment): what counts is the safe state the kill leads to.
    entries_before = loop.watch.last_status("emulator").counters["safe_entries"]
    loop.children.kill("runtime-1")  # SIGKILL: no goodbye, the token goes with the connection

    def dead_and_safe() -> bool:
        status = loop.watch.last_status("emulator")
        return status.state == "safe" and status.counters["consecutive_misses"] > 10

    wait_until(dead_and_safe, STATE_TIMEOUT_S, "the emulator's safe state")
    safe = loop.watch.last_status("emulator")
    periods_without_command = safe.counters["safe_since_period"] - safe.counters["last_command_period"]
    assert 0 <= periods_without_command <= 2, safe
    assert safe.reason in ("runtime liveliness token gone", "no command for 2 periods"), safe.reason

    commands_before = len(loop.watch.commands)
    loop.runtime(labels[0], name="runtime-2")
    wait_until(lambda: _emulator_states(loop)[-1] == "ok", STATE_TIMEOUT_S, "the loop to resume")
    wait_until(
        lambda: len(loop.watch.commands) >= commands_before + WARM_UP_COMMANDS,
        STATE_TIMEOUT_S,
        "commands from the restarted runtime",
    )
    resumed = loop.watch.last_status("emulator")
    assert resumed.counters["safe_entries"] >= entries_before + 1
    with loop.watch.lock:
        answered = [c.measurement_seq for c in loop.watch.commands[commands_before:]]
    assert answered == sorted(answered) and answered[0] > safe.counters["period"]  # the new runtime's


def test_ten_percent_message_loss_keeps_the_loop_stable_and_is_reported(loop: Loop, loop_store) -> None:
    _, labels = loop_store
    loop.runtime(labels[0], "--inject-loss", "0.1", "--loss-seed", "7")
    # A lost command costs the lockstep wait: keep it short so the run stays quick.
    loop.emulator("--mode", "lockstep", "--duration", "1.0", "--command-timeout", "0.02")
    assert loop.wait_exit("emulator") == 0
    summary = loop.emulator_summary()
    periods = summary["period"]
    assert periods == 2000
    # ~10 % of the periods, plus the few commands a loaded machine delivers after the timeout
    assert 0.06 * periods < summary["misses"] < 0.16 * periods, summary

    loop.children.stop("runtime")
    wait_until(
        lambda: (s := loop.watch.last_status("runtime")) is not None and s.state == "stopped",
        STATE_TIMEOUT_S,
        "the runtime's last status",
    )
    runtime = loop.watch.last_status("runtime")
    assert runtime.counters["injected_drops"] <= summary["misses"]
    assert summary["misses"] - summary["late"] <= runtime.counters["injected_drops"]
    # seen as sequence gaps, but for drops at the very end, which no later measurement reveals
    assert 0 <= runtime.counters["injected_drops"] - runtime.counters["lost"] <= 2
    assert loop.watch.status_of("emulator")[-1].misses == summary["misses"]  # the status reports it

    # Stable: on the reference over the last 0.2 s, with no run-away command.
    with loop.watch.lock:
        late = [m.omega_m for m in loop.watch.measurements if m.t >= 0.8]
        currents = [c.i_q_ref for c in loop.watch.commands if c.t >= 0.8]
    reference = SPEED_RPM * RAD_S_PER_RPM
    assert abs(np.mean(late) - reference) < 0.02 * reference
    assert np.max(np.abs(np.array(late) - reference)) < 0.05 * reference
    assert all(math.isfinite(i) and abs(i) <= 6.5 for i in currents)


def test_tampered_artefact_is_refused_at_start(loop: Loop, loop_store, tmp_path) -> None:
    store, labels = loop_store
    tampered = tmp_path / "tampered"
    shutil.copytree(store, tampered)
    name, version = labels[0].split("@")
    law = tampered / name / version / "law.json"
    law.write_bytes(law.read_bytes().replace(b'"outputs":[0,1]', b'"outputs":[1,0]', 1))
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.runtime",
            "serve",
            "runtime",
            "--drive",
            DRIVE,
            "--controller",
            labels[0],
            "--store",
            str(tampered),
            *loop.zenoh_args(),
        ],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert "refusing to start" in done.stderr and "law.json" in done.stderr, done.stderr


def test_bad_measurements_get_safe_commands_and_a_status(loop: Loop, loop_store) -> None:
    _, labels = loop_store
    loop.runtime(labels[0])
    publisher = loop.session.declare_publisher(drive_key(DRIVE, "measurement"))
    # The watcher's own subscriber matches the publisher too, so wait for the runtime's first status
    # instead: its link to this session is up, with the subscriptions exchanged.
    wait_until(lambda: loop.watch.last_status("runtime") is not None, STATE_TIMEOUT_S, "the runtime's status")

    def send(seq: int, omega_m: float, i_q: float = 0.0) -> None:
        publisher.put(
            encode(Measurement(seq=seq, t=seq * 5e-4, theta_e=0.1, omega_m=omega_m, i_dq=(0.0, i_q)))
        )

    send(0, 10.0)
    send(1, math.nan)
    send(2, 10.0, i_q=math.inf)
    send(3, 1e6)
    send(4, 450.0)  # inside the plausible range, outside the law's box of x: saturated
    send(4, 450.0)  # a duplicate: ignored
    send(6, 10.0)  # seq 5 lost
    wait_until(lambda: len(loop.watch.commands) >= 6, STATE_TIMEOUT_S, "six commands")
    with loop.watch.lock:
        commands = {c.measurement_seq: c for c in loop.watch.commands}
    assert sorted(commands) == [0, 1, 2, 3, 4, 6]
    assert [commands[k].safe for k in (0, 1, 2, 3, 4, 6)] == [False, True, True, True, False, False]
    assert all(commands[k].i_q_ref == 0.0 for k in (1, 2, 3))
    assert not commands[0].saturated and commands[4].saturated

    wait_until(
        lambda: any("not finite" in s.reason for s in loop.watch.status_of("runtime")),
        STATE_TIMEOUT_S,
        "a status naming the rejected measurement",
    )
    degraded = next(s for s in loop.watch.status_of("runtime") if "not finite" in s.reason)
    assert degraded.state == "degraded"
    wait_until(
        lambda: loop.watch.last_status("runtime").counters.get("duplicates") == 1,
        STATE_TIMEOUT_S,
        "the duplicate counted",
    )
    counters = loop.watch.last_status("runtime").counters
    # after the jump to 450 rad/s the observer's σ stays outside the box for a while: at least one
    assert counters["rejected"] == 3 and counters["saturated"] >= 1 and counters["lost"] == 1
    publisher.undeclare()


def test_hot_swap_misses_no_period(loop: Loop, loop_store) -> None:
    _, labels = loop_store
    loop.runtime(labels[0])
    loop.emulator("--mode", "lockstep", "--duration", "1.0")
    wait_until(lambda: len(loop.watch.commands) >= WARM_UP_COMMANDS, STATE_TIMEOUT_S, "the loop to run")
    # The request `empc runtime swap` sends, from the test's session (a new process would take
    # longer to start than the loop takes to finish).
    replies = list(loop.session.get(f"{swap_key(DRIVE)}?controller={labels[1]}", timeout=60.0))
    assert len(replies) == 1 and replies[0].ok is not None, replies[0].err.payload.to_string()
    answer = json.loads(replies[0].ok.payload.to_bytes())
    assert answer["previous"] == labels[0] and answer["controller"] == labels[1] and answer["bumpless"]
    assert loop.wait_exit("emulator") == 0
    summary = loop.emulator_summary()
    assert summary["misses"] == 0 and summary["commands"] == 2000, summary
    with loop.watch.lock:
        commands = list(loop.watch.commands)
    assert [c.measurement_seq for c in commands] == list(range(2000))
    used = [c.controller for c in commands]
    switch = used.index(labels[1])
    assert switch > 0 and set(used[:switch]) == {labels[0]} and set(used[switch:]) == {labels[1]}
