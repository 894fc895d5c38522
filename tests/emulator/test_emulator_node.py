"""The emulator process on its own: it refuses to run lockstep without a runtime, and says so."""

from __future__ import annotations

import json

import pytest

from services.bus import Truth
from services.emulator.node import NO_RUNTIME, truth_message
from services.plants import PMSMDrive
from tests.integration.loop import Loop, wait_until


def test_truth_message_carries_every_internal_step() -> None:
    drive = PMSMDrive(seed=0)
    _, batch = drive.step(1.0)
    message = truth_message(7, batch)
    assert isinstance(message, Truth) and message.seq == 7
    assert len(message.t) == drive.config.n_c
    assert message.tau_m == batch.tau_m.tolist() and message.i_abc[3] == tuple(batch.i_abc[3])


def test_lockstep_without_runtime_gives_up_with_a_safe_status(loop: Loop) -> None:
    loop.emulator("--mode", "lockstep", "--duration", "1", "--start-timeout", "1")
    assert loop.wait_exit("emulator") == 1
    summary = json.loads(loop.children.output("emulator").split("emulator: done ", 1)[1].splitlines()[0])
    assert summary["reason"] == NO_RUNTIME and summary["period"] == 0
    wait_until(
        lambda: any(s.reason == NO_RUNTIME for s in loop.watch.status_of("emulator")),
        10.0,
        "the final status",
    )
    states = [s.state for s in loop.watch.status_of("emulator")]
    assert "safe" in states and states[-1] == "stopped"


#: Commands the lockstep loop exchanges before the runtime is killed, and after it is back.
WARM_UP_COMMANDS = 200
#: Bound of the waits for a state change (s).
STATE_TIMEOUT_S = 30.0


@pytest.mark.parametrize("handler", ["callback", "direct"])
def test_lockstep_runtime_killed_goes_safe_and_resumes(loop: Loop, loop_store, handler: str) -> None:
    # Lockstep runs each period in the command callback: without commands, the main thread must
    # still notice the token going, drive the safe state on its own, and hand back to the callbacks.
    _, labels = loop_store
    loop.runtime(labels[0], "--handler", handler, name="runtime-1")
    loop.emulator("--mode", "lockstep", "--handler", handler)
    wait_until(lambda: len(loop.watch.commands) >= WARM_UP_COMMANDS, STATE_TIMEOUT_S, "the loop to run")
    loop.children.kill("runtime-1")

    def state_is(state: str) -> bool:
        status = loop.watch.last_status("emulator")
        return status is not None and status.state == state

    wait_until(lambda: state_is("safe"), STATE_TIMEOUT_S, "the emulator's safe state")
    safe = loop.watch.last_status("emulator")
    assert safe.reason == "runtime liveliness token gone", safe.reason
    assert 0 <= safe.counters["safe_since_period"] - safe.counters["last_command_period"] <= 2, safe

    commands_before = len(loop.watch.commands)
    loop.runtime(labels[0], "--handler", handler, name="runtime-2")
    wait_until(lambda: state_is("ok"), STATE_TIMEOUT_S, "the loop to resume")
    wait_until(
        lambda: len(loop.watch.commands) >= commands_before + WARM_UP_COMMANDS,
        STATE_TIMEOUT_S,
        "commands from the restarted runtime",
    )
    assert loop.children.stop("emulator") == 0
    summary = json.loads(loop.children.output("emulator").split("emulator: done ", 1)[1].splitlines()[0])
    assert summary["reason"] == "stopped by signal"
    assert summary["safe_entries"] == 1 and summary["safe_periods"] > 0
    with loop.watch.lock:
        answered = [c.measurement_seq for c in loop.watch.commands[commands_before:]]
        seqs = [m.seq for m in loop.watch.measurements]
    assert answered == sorted(answered) and answered[0] > safe.counters["period"]  # the new runtime's
    assert seqs == list(range(len(seqs)))  # one measurement per period, through the safe state too
