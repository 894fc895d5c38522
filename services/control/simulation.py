"""Closed-loop scenario runner: a speed controller of paper A on the PMSM drive emulator.

The scenario is paper A's: a speed-reference step from standstill at t = 0, optionally a load-torque
step on over [load_from, load_to). rpm appears only in the arguments; inside everything is SI.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from services.control.base import SpeedController
from services.plants import LoadProfile, PMSMDrive

#: rad/s per rpm.
RAD_S_PER_RPM = 2.0 * math.pi / 60.0
#: The progress callback is called this many times over a run (and once at the end).
PROGRESS_UPDATES = 100


@dataclass(frozen=True)
class SimulationResult:
    """Everything a run produced: per speed period (measurement and command) and per current step (truth).

    Attributes
    ----------
    t: time of each speed-loop sample (s), shape (N,).
    omega_ref: speed reference (rad/s).
    omega_m: measured speed, the FOAW estimate (rad/s).
    theta_e: electrical angle from the encoder (rad).
    i_d, i_q: measured d-q currents (A).
    i_q_ref: the controller's command, applied over [t_k, t_k + T_s) (A).
    truth_t, truth_theta_e, truth_omega_m, truth_tau_m: the drive's true signals at every current-loop
        step (s, rad, rad/s, Nm), shape (N·n_c,).
    truth_i_abc, truth_i_dq: true phase and d-q currents (A), shapes (N·n_c, 3) and (N·n_c, 2).
    config: the scenario, the controller's class and the drive's full configuration.
    """

    t: np.ndarray
    omega_ref: np.ndarray
    omega_m: np.ndarray
    theta_e: np.ndarray
    i_d: np.ndarray
    i_q: np.ndarray
    i_q_ref: np.ndarray
    truth_t: np.ndarray
    truth_theta_e: np.ndarray
    truth_omega_m: np.ndarray
    truth_tau_m: np.ndarray
    truth_i_abc: np.ndarray
    truth_i_dq: np.ndarray
    config: dict = field(default_factory=dict)


def run_scenario(
    controller: SpeedController,
    drive: PMSMDrive,
    speed_rpm: float,
    duration: float,
    load_nm: float = 0.0,
    load_from: float | None = None,
    load_to: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run a speed step from standstill to speed_rpm at t = 0 for duration seconds.

    Parameters
    ----------
    controller: the speed controller under test; it is reset first and must share the drive's T_s.
    drive: the drive emulator; it is reset first and its load profile is replaced by this scenario's.
    speed_rpm: speed reference after the step (rpm).
    duration: simulated time (s), rounded to whole speed periods.
    load_nm, load_from, load_to: load torque T_L (Nm) on over [load_from, load_to) (s); None for
        load_from means from t = 0, None for load_to means to the end.
    progress: called as progress(done, total) in speed periods, about PROGRESS_UPDATES times.
    """
    if not math.isclose(controller.T_s, drive.T_s, rel_tol=1e-12):
        raise ValueError(f"controller period {controller.T_s} s differs from the drive's {drive.T_s} s")
    n = int(round(duration / drive.T_s))
    if n < 1:
        raise ValueError(f"duration {duration} s is shorter than one speed period ({drive.T_s} s)")
    drive.load = LoadProfile(load_nm, load_from, load_to)
    drive.reset()
    controller.reset()
    omega_ref = speed_rpm * RAD_S_PER_RPM
    n_c = drive.config.n_c

    meas = np.empty((n, 5))
    cmd = np.empty(n)
    truth_t = np.empty(n * n_c)
    truth_theta = np.empty(n * n_c)
    truth_omega = np.empty(n * n_c)
    truth_tau = np.empty(n * n_c)
    truth_abc = np.empty((n * n_c, 3))
    truth_dq = np.empty((n * n_c, 2))

    every = max(1, n // PROGRESS_UPDATES)
    sample = drive.sample
    for k in range(n):
        meas[k] = (sample.t, sample.omega_m, sample.theta_e, sample.i_d, sample.i_q)
        i_q_ref = controller.update(sample, omega_ref)
        cmd[k] = i_q_ref
        sample, truth = drive.step(i_q_ref)
        sl = slice(k * n_c, (k + 1) * n_c)
        truth_t[sl] = truth.t
        truth_theta[sl] = truth.theta_e
        truth_omega[sl] = truth.omega_m
        truth_tau[sl] = truth.tau_m
        truth_abc[sl] = truth.i_abc
        truth_dq[sl] = truth.i_dq
        if progress is not None and (k + 1) % every == 0:
            progress(k + 1, n)
    if progress is not None and n % every != 0:
        progress(n, n)

    config = {
        "scenario": {
            "speed_rpm": speed_rpm,
            "duration": n * drive.T_s,
            "load_nm": load_nm,
            "load_from": load_from,
            "load_to": load_to,
        },
        "controller": type(controller).__name__,
        "drive": drive.to_dict(),
    }
    return SimulationResult(
        t=meas[:, 0].copy(),
        omega_ref=np.full(n, omega_ref),
        omega_m=meas[:, 1].copy(),
        theta_e=meas[:, 2].copy(),
        i_d=meas[:, 3].copy(),
        i_q=meas[:, 4].copy(),
        i_q_ref=cmd,
        truth_t=truth_t,
        truth_theta_e=truth_theta,
        truth_omega_m=truth_omega,
        truth_tau_m=truth_tau,
        truth_i_abc=truth_abc,
        truth_i_dq=truth_dq,
        config=config,
    )
