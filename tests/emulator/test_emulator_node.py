"""The emulator process on its own: it refuses to run lockstep without a runtime, and says so."""

from __future__ import annotations

import json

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
