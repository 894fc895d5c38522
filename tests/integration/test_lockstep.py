"""Lockstep over Zenoh between separate processes: deterministic, and equal to the offline run."""

from __future__ import annotations

import numpy as np

from services.bus import Command, Measurement
from services.control.simulation import run_scenario
from services.plants import LoadProfile, PMSMDrive
from services.runtime.artefacts import ControllerRef, load_from_store
from services.runtime.controller import build_controller
from tests.integration.loop import Loop, wait_until

#: 0.25 s of drive time: 500 periods, the speed step and part of the rise.
DURATION_S = 0.25
PERIODS = 500
SEED = 3
SPEED_RPM = 2000.0
LOAD = ("--load-nm", "0.05", "--load-from", "0.1", "--load-to", "0.2")


def _run(loop: Loop, controller: str, name: str) -> tuple[list[Measurement], list[Command]]:
    before_m, before_c = len(loop.watch.measurements), len(loop.watch.commands)
    loop.runtime(controller, name=f"runtime-{name}")
    loop.emulator(
        "--mode",
        "lockstep",
        "--duration",
        str(DURATION_S),
        "--seed",
        str(SEED),
        *LOAD,
        name=f"emulator-{name}",
    )
    assert loop.wait_exit(f"emulator-{name}") == 0, loop.children.output(f"emulator-{name}")
    wait_until(lambda: len(loop.watch.commands) - before_c >= PERIODS, 10.0, "the last commands")
    loop.children.stop(f"runtime-{name}")
    with loop.watch.lock:
        return loop.watch.measurements[before_m:], loop.watch.commands[before_c:]


def _values(messages: list) -> list[dict]:
    # stamp is the wall clock at publication: the one field that may differ between runs
    return [m.model_dump(exclude={"stamp"}) for m in messages]


def test_lockstep_is_deterministic_and_matches_the_offline_run(loop: Loop, loop_store) -> None:
    _, labels = loop_store
    first_m, first_c = _run(loop, labels[0], "a")
    second_m, second_c = _run(loop, labels[0], "b")

    assert [m.seq for m in first_m] == list(range(PERIODS))
    assert [c.measurement_seq for c in first_c] == list(range(PERIODS))
    assert _values(first_m) == _values(second_m)
    assert _values(first_c) == _values(second_c)
    summary = loop.emulator_summary("emulator-a")
    assert summary["misses"] == 0 and summary["commands"] == PERIODS

    # The same controller built from the same artefact, offline with the scenario runner: the bus
    # must not change one bit of what the loop computes.
    controller = build_controller(load_from_store(loop.store, ControllerRef.parse(labels[0]))).controller
    drive = PMSMDrive(seed=SEED)
    offline = run_scenario(controller, drive, SPEED_RPM, DURATION_S, 0.05, 0.1, 0.2)
    assert drive.load == LoadProfile(0.05, 0.1, 0.2)
    np.testing.assert_array_equal(offline.omega_m, [m.omega_m for m in first_m])
    np.testing.assert_array_equal(offline.i_q_ref, [c.i_q_ref for c in first_c])
    assert max(m.omega_m for m in first_m) > 100.0  # the drive did accelerate
