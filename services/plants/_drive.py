"""The PMSM drive of paper A as the speed controller sees it: i_q_ref in, one measurement per T_s out."""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from services.control.base import SpeedSample

from ._current_loop import CurrentLoop, pi_update
from ._machine import PMSMModel, integrate, torque
from ._params import NOISE_BLOCK_SAMPLES, DriveConfig, PMSMParams, RippleConfig
from ._sensors import FOAW, TWO_PI, CurrentSensors, Encoder, encoder_count, encoder_theta_e, measure_currents

_SQRT3 = math.sqrt(3.0)
_PHASE_B = -2.0 * math.pi / 3.0
# Indices into PMSMDrive's sensor constants, what _sample takes.
_G_A, _OFFSET_A, _G_B, _OFFSET_B, _PER_RAD, _QUANTUM = range(6)
#: Columns of a period's truth table: t, θ_e, ω_m, τ_m, i_a, i_b, i_c, i_d, i_q.
_TRUTH_COLUMNS = 9


@numba.njit(cache=True)
def _load_torque(T_L: float, t_on: float, t_off: float, t: float) -> float:
    """:meth:`LoadProfile.__call__` with −∞ for an open t_on and +∞ for an open t_off."""
    if t < t_on or t >= t_off:
        return 0.0
    return T_L


@dataclass(frozen=True)
class LoadProfile:
    """Load torque T_L (Nm) of paper A (2), on over t_on ≤ t < t_off.

    None for t_on means from the start, None for t_off means to the end. The load is a signed torque
    opposing positive rotation, like the paper's powder clutch at positive speed.
    """

    T_L: float = 0.0
    t_on: float | None = None
    t_off: float | None = None

    @functools.cached_property
    def window(self) -> tuple[float, float, float]:
        """(T_L, t_on, t_off) with −∞ and +∞ for the open ends: what the compiled steps take."""
        return (
            self.T_L,
            -math.inf if self.t_on is None else self.t_on,
            math.inf if self.t_off is None else self.t_off,
        )

    def __call__(self, t: float) -> float:
        """T_L at time t (s)."""
        return _load_torque(*self.window, t)


class TruthBatch(NamedTuple):
    """The drive's internal signals over one speed period, one entry per current-loop step (a
    NamedTuple, made every period).

    Each entry is the state at the end of a current-loop step (the `truth` bus message).

    Attributes
    ----------
    t: time (s), shape (n,).
    theta_e: true electrical angle, wrapped to [0, 2π) (rad).
    omega_m: true mechanical speed (rad/s).
    tau_m: generated torque T_E + T_R (Nm).
    i_abc: true phase currents (A), shape (n, 3).
    i_dq: true d-q currents (A), shape (n, 2).
    """

    t: np.ndarray
    theta_e: np.ndarray
    omega_m: np.ndarray
    tau_m: np.ndarray
    i_abc: np.ndarray
    i_dq: np.ndarray


class PMSMDrive:
    """PMSM, averaged SV-PWM inverter, sensors and FOC current loop of paper A, stepped per speed period.

    One :meth:`step` takes the q-axis current reference of the speed controller and advances n_c
    current-loop periods (10 × 50 µs = T_s = 0.5 ms). Per current-loop period the drive

    1. samples the phase currents (with sensor offset, gain error and noise) and the encoder;
    2. runs the d-q PI current loop (i_d_ref = 0) on those samples;
    3. applies the voltage computed one period earlier (computation delay), which the averaged inverter
       holds in the stationary frame, and integrates the machine with RK4 (see :mod:`._machine`).

    At the end of the speed period FOAW turns the encoder position into the measured speed.

    Parameters
    ----------
    params: machine parameters (Table 2).
    ripple: torque ripple causes and their amplitudes.
    config: timing, current-loop tuning, sensors and integration.
    seed: seed of the current-sensor noise; equal seeds give bit-identical runs.
    load: load-torque profile, also settable later through the ``load`` attribute.
    """

    def __init__(
        self,
        params: PMSMParams | None = None,
        ripple: RippleConfig | None = None,
        config: DriveConfig | None = None,
        seed: int = 0,
        load: LoadProfile | None = None,
    ) -> None:
        self.params = params if params is not None else PMSMParams()
        self.ripple = ripple if ripple is not None else RippleConfig()
        self.config = config if config is not None else DriveConfig()
        self.seed = seed
        self.load = load if load is not None else LoadProfile()
        p, c = self.params, self.config
        self.model = PMSMModel(p, self.ripple)
        self.encoder = Encoder(c.encoder_counts, p.p)
        self.foaw = FOAW(c.T_s, c.foaw_window_max, c.foaw_noise_bound * self.encoder.quantum)
        r = self.ripple
        self.sensors = CurrentSensors(r.offset_a, r.offset_b, r.gain_a, r.gain_b)
        self.current_loop = CurrentLoop(p.R_s, p.L_d, p.L_q, p.psi_f, p.u_DC, c.T_c, c.current_bandwidth_hz)
        s, e = self.sensors, self.encoder
        self._sensor_constants = np.array([s.g_a, s.offset_a, s.g_b, s.offset_b, e._per_rad, e.quantum])
        # The first period in a process loads the compiled steps, and the first clipped voltage sets up
        # their call to Python's hypot (svpwm_limit): tens of ms each, here rather than in a period of
        # a drive that runs against the wall clock. From standstill, this reference asks for u_q = u_DC
        # in the first step, beyond the linear range u_DC/√3. reset() undoes the period.
        self.reset()
        self.step(p.u_DC / self.current_loop.K_p_q)
        self.reset()

    @property
    def T_s(self) -> float:
        """Speed-loop period (s)."""
        return self.config.T_s

    def reset(self) -> None:
        """Standstill at θ = 0, zero currents, zero voltage, fresh noise from the seed."""
        self._rng = np.random.default_rng(self.seed)
        self._noise_block, self._noise_used = np.empty(0), 0
        self._x = (0.0, 0.0, 0.0, 0.0)
        self._t = 0.0
        self._k = 0
        self._u_pending = (0.0, 0.0)
        self.current_loop.reset()
        count = self.encoder.count(0.0)
        self.foaw.reset(self.encoder.theta_m(count))
        self._omega_hat = 0.0
        self._sample_currents((0.0, 0.0, 0.0), self._noise(2), 0)
        self._sample = SpeedSample(0.0, self._theta_hat, 0.0, self._i_d_hat, self._i_q_hat)

    def _noise(self, n: int) -> np.ndarray:
        """The next n samples of the current-sensor noise (A)."""
        start = self._noise_used
        if start + n > self._noise_block.size:
            fresh = self.config.current_noise_std * self._rng.standard_normal(max(n, NOISE_BLOCK_SAMPLES))
            self._noise_block, start = np.concatenate([self._noise_block[start:], fresh]), 0
        self._noise_used = start + n
        return self._noise_block[start:start + n]

    @property
    def sample(self) -> SpeedSample:
        """The latest measurement: at t = 0 after a reset, else the one :meth:`step` returned last."""
        return self._sample

    def _sample_currents(self, i_abc: tuple[float, float, float], noise: np.ndarray, j: int) -> None:
        """Sample the true phase currents i_abc and the encoder; keep the measured angle and d-q currents."""
        self._count, self._theta_hat, self._i_d_hat, self._i_q_hat = _sample(
            self._sensor_constants,
            self.params.p,
            self.encoder.counts_per_rev,
            self._x[3],
            i_abc[0],
            i_abc[1],
            noise[j],
            noise[j + 1],
        )

    def step(self, i_q_ref: float) -> tuple[SpeedSample, TruthBatch]:
        """Advance one speed period T_s with the q-axis current reference i_q_ref (A).

        Returns the measurement at the end of the period and the truth at every current-loop step.
        """
        # The n_c current-loop steps run compiled (_current_steps): at 20 000 steps per second of drive
        # time, the Python frames of the steps were most of the period's cost.
        cfg = self.config
        n_c = cfg.n_c
        loop = self.current_loop
        table = np.empty((n_c, _TRUTH_COLUMNS))
        (
            *x, u_alpha, u_beta, i_d_hat, i_q_hat, theta_hat, loop.I_d, loop.I_q, k, t, count
        ) = _current_steps(
            self.model.constants,
            loop.gains,
            self._sensor_constants,
            self.params.p,
            self.encoder.counts_per_rev,
            self._x,
            self._u_pending,
            (self._i_d_hat, self._i_q_hat, self._theta_hat),
            (loop.I_d, loop.I_q),
            self.params.p * self._omega_hat,
            i_q_ref,
            self._noise(2 * n_c),
            self.load.window,
            self._k,
            self._t,
            cfg.T_c,
            cfg.T_c / cfg.n_sub,
            cfg.n_sub,
            table,
        )
        self._x, self._k, self._t, self._count = tuple(x), k, t, count
        self._u_pending = (u_alpha, u_beta)
        self._i_d_hat, self._i_q_hat, self._theta_hat = i_d_hat, i_q_hat, theta_hat
        self._omega_hat = self.foaw.update(self.encoder.theta_m(count))
        self._sample = SpeedSample(t, theta_hat, self._omega_hat, i_d_hat, i_q_hat)
        # one array for the period, the fields are views of its columns
        truth = TruthBatch(
            t=table[:, 0],
            theta_e=table[:, 1],
            omega_m=table[:, 2],
            tau_m=table[:, 3],
            i_abc=table[:, 4:7],
            i_dq=table[:, 7:9],
        )
        return self._sample, truth

    def to_dict(self) -> dict:
        """The full configuration, for the outputs to carry: parameters, ripple, timing, seed, load."""
        return {
            "params": dataclasses.asdict(self.params),
            "ripple": dataclasses.asdict(self.ripple),
            "config": dataclasses.asdict(self.config),
            "seed": self.seed,
            "load": dataclasses.asdict(self.load),
        }


@numba.njit(cache=True)
def _sample(
    s: np.ndarray,
    p: int,
    counts_per_rev: int,
    theta_e: float,
    i_a: float,
    i_b: float,
    n_a: float,
    n_b: float,
) -> tuple[int, float, float, float]:
    """What the drive samples: (encoder count, θ̂_e, î_d, î_q) from the true θ_e, i_a, i_b and the noise.

    s holds the sensors' and the encoder's constants (indices _G_A … _QUANTUM).
    """
    ia_m, ib_m = measure_currents(s[_G_A], s[_OFFSET_A], s[_G_B], s[_OFFSET_B], i_a, i_b, n_a, n_b)
    count = encoder_count(s[_PER_RAD], theta_e / p)
    theta_hat = encoder_theta_e(p, counts_per_rev, s[_QUANTUM], count)
    # Clarke with i_c = −i_a − i_b, then Park at the encoder angle
    i_beta = (ia_m + 2.0 * ib_m) / _SQRT3
    c = math.cos(theta_hat)
    sn = math.sin(theta_hat)
    return count, theta_hat, ia_m * c + i_beta * sn, i_beta * c - ia_m * sn


@numba.njit(cache=True)
def _phase_currents(i_d: float, i_q: float, theta_e: float) -> tuple[float, float, float]:
    """Inverse amplitude-invariant Park transform: (i_a, i_b, i_c) (A) from (i_d, i_q) at θ_e."""
    i_a = i_d * math.cos(theta_e) - i_q * math.sin(theta_e)
    i_b = i_d * math.cos(theta_e + _PHASE_B) - i_q * math.sin(theta_e + _PHASE_B)
    return i_a, i_b, -i_a - i_b


@numba.njit(cache=True)
def _current_steps(
    c: np.ndarray,
    g: np.ndarray,
    s: np.ndarray,
    p: int,
    counts_per_rev: int,
    x: tuple[float, float, float, float],
    u: tuple[float, float],
    hat: tuple[float, float, float],
    integrators: tuple[float, float],
    omega_e_hat: float,
    i_q_ref: float,
    noise: np.ndarray,
    load: tuple[float, float, float],
    k: int,
    t: float,
    T_c: float,
    h: float,
    n_sub: int,
    rows: np.ndarray,
) -> tuple:
    """The current-loop steps of one speed period (:meth:`PMSMDrive.step`); row j of ``rows``: step j's truth.

    Per step: the PI loop on the last samples (constants g, integrators), the machine over T_c in n_sub
    RK4 steps of h under the voltage computed one step earlier (u), then the samples (constants s) with
    noise[2j], noise[2j + 1]. The load (T_L, t_on, t_off) acts at each step's start time t. Returns
    (i_d, i_q, ω_m, θ_e, u_α, u_β, î_d, î_q, θ̂_e, I_d, I_q, k, t, count) after the last step.
    """
    i_d, i_q, w, th = x
    u_alpha, u_beta = u
    i_d_hat, i_q_hat, theta_hat = hat
    I_d, I_q = integrators
    T_L, t_on, t_off = load
    count = 0
    for j in range(rows.shape[0]):
        u_next_alpha, u_next_beta, I_d, I_q = pi_update(
            g, I_d, I_q, 0.0, i_q_ref, i_d_hat, i_q_hat, theta_hat, omega_e_hat
        )
        i_d, i_q, w, th = integrate(
            c, i_d, i_q, w, th, u_alpha, u_beta, _load_torque(T_L, t_on, t_off, t), h, n_sub
        )
        u_alpha, u_beta = u_next_alpha, u_next_beta
        k += 1
        t = k * T_c
        i_a, i_b, i_c = _phase_currents(i_d, i_q, th)
        count, theta_hat, i_d_hat, i_q_hat = _sample(
            s, p, counts_per_rev, th, i_a, i_b, noise[2 * j], noise[2 * j + 1]
        )
        rows[j, 0] = t
        rows[j, 1] = th % TWO_PI
        rows[j, 2] = w
        rows[j, 3] = torque(c, i_d, i_q, th)
        rows[j, 4] = i_a
        rows[j, 5] = i_b
        rows[j, 6] = i_c
        rows[j, 7] = i_d
        rows[j, 8] = i_q
    return i_d, i_q, w, th, u_alpha, u_beta, i_d_hat, i_q_hat, theta_hat, I_d, I_q, k, t, count
