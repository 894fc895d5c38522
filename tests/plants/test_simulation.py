"""The scenario runner: shapes, timing, reference step, load window, progress, recorded config."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.control.base import SpeedSample
from services.control.simulation import RAD_S_PER_RPM, run_scenario
from services.plants import PMSMDrive


class _ConstantCurrent:
    """A controller that commands a fixed i_q_ref and records what it is given."""

    T_s = 0.5e-3

    def __init__(self, i_q_ref: float) -> None:
        self.i_q_ref = i_q_ref
        self.seen: list[tuple[SpeedSample, float]] = []

    def reset(self) -> None:
        self.seen = []

    def update(self, sample: SpeedSample, omega_ref: float) -> float:
        self.seen.append((sample, omega_ref))
        return self.i_q_ref


def test_result_arrays_have_one_entry_per_period_and_per_current_step() -> None:
    ctrl = _ConstantCurrent(1.0)
    out = run_scenario(ctrl, PMSMDrive(), 500.0, 0.01)
    assert out.t.shape == (20,) and out.i_q_ref.shape == (20,)
    assert out.truth_t.shape == (200,) and out.truth_i_abc.shape == (200, 3)
    assert np.allclose(out.t, np.arange(20) * 0.5e-3)
    assert np.allclose(out.truth_t, np.arange(1, 201) * 50e-6)
    assert np.all(out.i_q_ref == 1.0)


def test_reference_is_a_step_in_rad_per_second_from_t0() -> None:
    ctrl = _ConstantCurrent(0.0)
    out = run_scenario(ctrl, PMSMDrive(), 2000.0, 0.002)
    assert np.all(out.omega_ref == pytest.approx(2000.0 * 2 * math.pi / 60))
    assert ctrl.seen[0][0].t == 0.0 and ctrl.seen[0][1] == pytest.approx(2000.0 * RAD_S_PER_RPM)


def test_load_window_slows_the_rotor_only_while_on() -> None:
    # 1 A accelerates; a 0.2 Nm load > K_t·1 A decelerates while on
    free = run_scenario(_ConstantCurrent(1.0), PMSMDrive(), 0.0, 0.04)
    loaded = run_scenario(_ConstantCurrent(1.0), PMSMDrive(), 0.0, 0.04, 0.2, 0.01, 0.02)
    before = loaded.truth_t <= 0.01
    assert np.array_equal(free.truth_omega_m[before], loaded.truth_omega_m[before])
    on = (loaded.truth_t > 0.011) & (loaded.truth_t <= 0.02)
    assert np.all(np.diff(loaded.truth_omega_m[on]) < 0.0)
    assert loaded.config["drive"]["load"] == {"T_L": 0.2, "t_on": 0.01, "t_off": 0.02}


def test_progress_reaches_the_total() -> None:
    calls: list[tuple[int, int]] = []
    run_scenario(
        _ConstantCurrent(0.5), PMSMDrive(), 100.0, 0.0505, progress=lambda k, n: calls.append((k, n))
    )
    assert calls[-1] == (101, 101)
    assert all(b[0] > a[0] for a, b in zip(calls, calls[1:], strict=False))


def test_config_records_scenario_controller_and_drive() -> None:
    out = run_scenario(_ConstantCurrent(0.5), PMSMDrive(seed=4), 300.0, 0.005)
    assert out.config["scenario"]["speed_rpm"] == 300.0
    assert out.config["controller"] == "_ConstantCurrent"
    assert out.config["drive"]["seed"] == 4


def test_mismatched_periods_are_refused() -> None:
    ctrl = _ConstantCurrent(0.0)
    ctrl.T_s = 1e-3
    with pytest.raises(ValueError, match="period"):
        run_scenario(ctrl, PMSMDrive(), 100.0, 0.01)
