"""The whole drive under a PI speed loop: determinism, recorded configuration, ripple orders by cause."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from services.control.pi import PISpeedController
from services.control.simulation import run_scenario
from services.plants import DriveConfig, LoadProfile, PMSMDrive, RippleConfig
from tests.conftest import script_output

SPEED_RPM = 1200.0
P = 5
F_E = SPEED_RPM / 60.0 * P  # electrical frequency (Hz)
LOAD_NM = 0.08


def _steady_torque_spectrum(ripple: RippleConfig) -> dict[int, float]:
    """Amplitude of τ_m at electrical orders 1…13 over the last 0.1 s of a 0.35 s run to 1200 rpm.

    A load holds i_q near 1.3 A, so that the current-proportional causes (sensor gain) stand out of
    the encoder's quantisation ripple.
    """
    drive = PMSMDrive(ripple=ripple, config=DriveConfig(current_noise_std=0.0))
    result = run_scenario(PISpeedController(), drive, SPEED_RPM, 0.35, load_nm=LOAD_NM, load_from=0.0)
    dt = drive.config.T_c
    n = int(round(0.1 * F_E)) * int(round(1.0 / (F_E * dt)))  # whole electrical periods: 10 samples each
    tau = result.truth_tau_m[-n:]
    spectrum = np.abs(np.fft.rfft(tau - tau.mean())) * 2.0 / n
    periods = n * dt * F_E
    return {order: float(spectrum[int(round(order * periods))]) for order in range(1, 14)}


def _dominant(spectrum: dict[int, float]) -> int:
    return max(spectrum, key=spectrum.get)


@pytest.mark.parametrize(
    ("ripple", "order"),
    [
        (RippleConfig.only(offset_a=0.05), 1),
        (RippleConfig.only(gain_a=0.05), 2),
        (RippleConfig.only(psi_5=0.03), 6),
        (RippleConfig.only(T_cog_12=0.004), 12),
    ],
    ids=["sensor-offset", "sensor-gain", "flux-5th", "cogging-12"],
)
def test_each_cause_gives_its_torque_order(ripple: RippleConfig, order: int) -> None:
    spectrum = _steady_torque_spectrum(ripple)
    assert _dominant(spectrum) == order
    assert spectrum[order] > 1e-3


def _run(seed: int) -> tuple[np.ndarray, np.ndarray]:
    drive = PMSMDrive(ripple=RippleConfig.only(offset_a=0.01, gain_b=0.01), seed=seed)
    out = run_scenario(PISpeedController(), drive, 600.0, 0.05)
    return out.omega_m, out.truth_i_abc


def test_same_seed_gives_identical_runs() -> None:
    w1, i1 = _run(7)
    w2, i2 = _run(7)
    assert np.array_equal(w1, w2) and np.array_equal(i1, i2)


def test_different_seeds_give_different_noise() -> None:
    _, i1 = _run(7)
    _, i2 = _run(8)
    assert not np.array_equal(i1, i2)


def test_reset_restarts_the_same_run() -> None:
    drive = PMSMDrive(seed=3)
    first = [drive.step(1.0)[0] for _ in range(20)]
    drive.reset()
    again = [drive.step(1.0)[0] for _ in range(20)]
    assert first == again


def test_configuration_is_recorded_as_json() -> None:
    drive = PMSMDrive(ripple=RippleConfig.only(psi_5=0.02), seed=11, load=LoadProfile(0.1, 7.0, 9.0))
    record = json.loads(json.dumps(drive.to_dict()))
    assert record["seed"] == 11
    assert record["ripple"]["psi_5"] == 0.02
    assert record["load"] == {"T_L": 0.1, "t_on": 7.0, "t_off": 9.0}
    assert record["config"]["encoder_counts"] == 20000
    assert record["params"]["K_t"] == 0.0613


def test_truth_batch_shapes_and_timing() -> None:
    drive = PMSMDrive()
    sample, truth = drive.step(0.5)
    assert sample.t == pytest.approx(drive.T_s)
    assert truth.t.shape == (10,) and truth.i_abc.shape == (10, 3) and truth.i_dq.shape == (10, 2)
    assert np.allclose(np.diff(truth.t), drive.config.T_c)
    assert np.allclose(truth.i_abc.sum(axis=1), 0.0)


def test_load_profile_is_on_only_inside_its_window() -> None:
    load = LoadProfile(0.1, 7.0, 9.0)
    assert [load(t) for t in (6.999, 7.0, 8.5, 9.0)] == [0.0, 0.1, 0.1, 0.0]
    assert LoadProfile(0.2)(123.0) == 0.2


def test_measured_speed_follows_the_true_speed() -> None:
    drive = PMSMDrive()
    out = run_scenario(PISpeedController(), drive, 1000.0, 0.3)
    true_end = out.truth_omega_m[-1]
    assert true_end == pytest.approx(1000.0 * 2 * math.pi / 60, rel=5e-3)
    assert out.omega_m[-1] == pytest.approx(true_end, rel=5e-3)


#: Periods of hard references (steps of ±8 A, which saturate the voltage) under a load that comes and
#: goes, then the current loop alone on random inputs (most of them clipped), printed as bit patterns.
_BITS_SCRIPT = """
import numpy as np
from services.plants import CurrentLoop, LoadProfile, PMSMDrive
drive = PMSMDrive(seed=5, load=LoadProfile(0.05, 0.01, 0.03))
for k in range(120):
    sample, truth = drive.step(8.0 if k % 40 < 20 else -8.0)
    print(truth.t.tobytes().hex(), truth.i_abc.tobytes().hex(), truth.omega_m.tobytes().hex(),
          truth.tau_m.tobytes().hex(), sample.omega_m.hex(), sample.i_q.hex())
loop = CurrentLoop(0.5, 1e-3, 1.2e-3, 0.01, 24.0, 50e-6, 1000.0)
inputs = np.random.default_rng(1).uniform(-1.0, 1.0, (3000, 6)) * [5.0, 5.0, 5.0, 5.0, 7.0, 3000.0]
print(np.array([loop.update(*map(float, row)) for row in inputs]).tobytes().hex(), loop.I_q.hex())
"""


def test_compiled_drive_computes_what_its_python_source_does() -> None:
    # numba changes the speed of the current-loop steps (services.plants._drive), not one bit of them
    compiled = script_output(_BITS_SCRIPT, disable_jit=False)
    assert compiled == script_output(_BITS_SCRIPT, disable_jit=True) and len(compiled.splitlines()) == 121
