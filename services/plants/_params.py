"""Parameters of the PMSM drive emulator of paper A, and every default of the plant in one place.

Three frozen dataclasses describe a drive completely:

- :class:`PMSMParams`: the machine and its supply (paper A, Table 2);
- :class:`RippleConfig`: the physical causes of torque ripple (paper A, Appendix A), all amplitudes;
- :class:`DriveConfig`: loop timing, current-loop tuning, sensors and the integrator sub-step.

SI units throughout: A, V, Ω, H, Nm, kg·m², s, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

#: Rated torque of the 30 W, 3000 rpm machine (Nm): 30 W / (3000 rpm in rad/s).
TAU_RATED = 30.0 / (3000.0 * 2.0 * math.pi / 60.0)

#: Current-loop period T_c (s), paper A Section V.
T_CURRENT = 50e-6
#: Current-loop periods per speed-loop period: T_s = 10 T_c = 0.5 ms, paper A Section V.
CURRENT_STEPS_PER_SPEED_STEP = 10
#: RK4 sub-steps per current-loop period. Against solve_ivp (DOP853, rtol 1e-10) over 20 ms at 3000 rpm
#: with every flux and cogging harmonic on, 2 sub-steps (25 µs) leave a global error of 5e-6 A on the
#: currents and 3e-6 rad/s on the speed (tests/plants/test_integrator.py), far below the sensor noise
#: and the encoder quantum.
RK4_SUBSTEPS = 2
#: Relative margin on |u|² below which the compiled SV-PWM limit leaves a vector alone without computing
#: |u| the way Python's math.hypot does: far above the few ulps of error of either norm.
HYPOT_MARGIN = 1e-12
#: Bandwidth of the d-q PI current loops (Hz), tuned by pole-zero cancellation, paper A Section V.
CURRENT_BANDWIDTH_HZ = 1000.0
#: Incremental encoder resolution (counts per mechanical revolution), paper A Section V.
ENCODER_COUNTS = 20000
#: Longest FOAW window, in speed-loop samples (40 ms at T_s = 0.5 ms). Paper A does not give it; it is
#: part of the calibration (services/plants/calibration.py). With every ripple source off, the encoder
#: quantum alone, through the PI speed loop's K_p = 4.3 A·s/rad, gives at 2000 rpm (window 1–3 s):
#: TRF 231 % and SR 9 rpm at 20 samples (the windows collapse and the loop stays noisy), TRF 37.7 % at
#: 40, and TRF 33.9 % at 80, which leaves room for the physical ripple under Table 5's 37.5 %.
FOAW_WINDOW_MAX = 80
#: FOAW noise bound d, in encoder counts: a floor-quantised position is off by less than one count.
FOAW_NOISE_BOUND_COUNTS = 1.0
#: Standard deviation of the white noise on each phase-current sample (A), an ADC noise floor.
CURRENT_NOISE_STD = 2e-3
#: Current-sensor noise samples the drive draws from its generator at once (it takes 2 n_c a period):
#: the same sequence as period by period, without a generator call in each period.
NOISE_BLOCK_SAMPLES = 4000


#: Viscous friction as printed in paper A Table 2 (Nm·s/rad); see PMSMParams for why it is not the default.
TABLE_2_F = 6e-4


@dataclass(frozen=True)
class PMSMParams:
    """The surface-mounted PMSM and its inverter supply, paper A Table 2.

    Attributes
    ----------
    p: pole pairs.
    K_t: torque constant (Nm/A); T_E = K_t i_q, paper A (4).
    R_s: stator resistance per phase (Ω).
    L_d, L_q: d- and q-axis inductances (H).
    J: total inertia (kg·m²); F: viscous friction (Nm·s/rad), paper A (2).
    u_DC: DC-bus voltage (V).
    i_max: current limit (A).

    F departs from Table 2, which prints 6e-4 Nm·s/rad (``TABLE_2_F``). With that value, i_d = 0 and
    the SV-PWM linear range, the drive cannot hold the paper's own 3000 rpm: friction F ω needs
    i_q = 3.1 A there (0.19 Nm, twice the rated torque, a friction loss of 59 W in a 30 W motor), and
    R_s i_q + ω_e ψ_f with ω_e L_q i_q ask for 18.0 V against u_DC/√3 = 13.9 V. The steady speed then
    tops out at 2354 rpm unloaded and 1919 rpm with 0.1 Nm, so neither the 3000 rpm column of Table 5
    nor the 0.1 Nm load test at 2000 rpm could have been run. One decade less, 6e-5, is consistent with
    every experiment of the paper (tests/plants/test_current_loop.py checks both values). The same F
    holds for every controller.
    """

    p: int = 5
    K_t: float = 0.0613
    R_s: float = 1.4
    L_d: float = 1.12e-3
    L_q: float = 1.12e-3
    J: float = 3.386e-4
    F: float = 6e-5
    u_DC: float = 24.0
    i_max: float = 6.5

    @property
    def psi_f(self) -> float:
        """Permanent-magnet flux linkage ψ_f = K_t / (1.5 p) (Wb), from paper A (4)."""
        return self.K_t / (1.5 * self.p)

    @property
    def u_max(self) -> float:
        """Largest voltage vector of the SV-PWM linear range, u_DC/√3 (V, phase peak)."""
        return self.u_DC / math.sqrt(3.0)


@dataclass(frozen=True)
class RippleConfig:
    """Every cause of torque ripple of the emulator and its amplitude, paper A Appendix A.

    The generated torque is τ_m = T_E + T_R, paper A (2)–(5); T_R is never added by hand, it follows
    from the causes below.

    Attributes
    ----------
    T_cog_6, T_cog_12: cogging torque (Nm) at electrical orders 6 and 12, paper A (44):
        T_cog = T_cog_6 sin 6θ_e + T_cog_12 sin 12θ_e (6 slots, 10 poles: m = 30 per mechanical
        revolution, 6 per electrical one).
    psi_5, psi_7, psi_11, psi_13: harmonics of the phase PM flux linkage, per unit of ψ_f:
        ψ_a(θ_e) = ψ_f (cos θ_e + Σ_n psi_n cos nθ_e). The n-th gives an n·psi_n back-EMF harmonic and,
        in the d-q frame, flux and torque at orders 6 and 12, paper A (45).
    offset_a, offset_b: DC offsets of the phase-a and phase-b current sensors (A); the current loop
        regulates the wrong currents, which gives torque at order 1.
    gain_a, gain_b: relative gain errors of the two current sensors; they unbalance the true currents,
        which gives torque at order 2, paper A (46).

    The defaults are the calibration of issue 3, frozen (``python -m services.plants.calibration``,
    re-run on 16 Dec 2026 for the drive with F = 6e-5 Nm·s/rad; the first calibration predates that
    correction): back-EMF harmonics e_5, e_7, e_11, e_13 = 4 %, 2.4 %, 1 %, 0.6 % (ψ_n = e_n / n),
    cogging 1.25 mNm and 0.5 mNm (1.3 % and 0.5 % of rated torque), sensor offsets +60 mA and −36 mA
    (0.6 % of a ±10 A range), gain errors ±3 %. With the PI baseline at 2000 rpm (steady window 1–3 s,
    seeds 0 and 1) they give TRF 37.3 % (target 37.5 %), THD 22.2 % (target 21.1 %), both within ±15 %,
    and SR 1.06 rpm on the FOAW speed, 0.71 rpm true (target 21 rpm), which no plausible amplitude
    reaches: see services/plants/calibration.py.
    """

    T_cog_6: float = 1.25e-3
    T_cog_12: float = 0.5e-3
    psi_5: float = 0.040 / 5
    psi_7: float = 0.024 / 7
    psi_11: float = 0.010 / 11
    psi_13: float = 0.006 / 13
    offset_a: float = 0.060
    offset_b: float = -0.036
    gain_a: float = 0.030
    gain_b: float = -0.030

    @classmethod
    def none(cls) -> RippleConfig:
        """An ideal drive: sinusoidal flux, no cogging, perfect current sensors."""
        return cls(**{f.name: 0.0 for f in fields(cls)})

    @classmethod
    def only(cls, **amplitudes: float) -> RippleConfig:
        """The ideal drive with just the given causes, e.g. ``RippleConfig.only(psi_5=0.02)``."""
        return replace(cls.none(), **amplitudes)


@dataclass(frozen=True)
class DriveConfig:
    """Timing, current-loop tuning, sensors and integration of the drive emulator.

    Attributes
    ----------
    T_c: current-loop period (s). n_c: current-loop periods per speed-loop period (T_s = n_c T_c).
    n_sub: RK4 sub-steps per current-loop period.
    current_bandwidth_hz: PI current-loop bandwidth (Hz), pole-zero cancellation.
    encoder_counts: encoder counts per mechanical revolution.
    foaw_window_max: longest FOAW window (speed-loop samples).
    foaw_noise_bound: FOAW noise bound d (encoder counts).
    current_noise_std: white noise on each phase-current sample (A).
    """

    T_c: float = T_CURRENT
    n_c: int = CURRENT_STEPS_PER_SPEED_STEP
    n_sub: int = RK4_SUBSTEPS
    current_bandwidth_hz: float = CURRENT_BANDWIDTH_HZ
    encoder_counts: int = ENCODER_COUNTS
    foaw_window_max: int = FOAW_WINDOW_MAX
    foaw_noise_bound: float = FOAW_NOISE_BOUND_COUNTS
    current_noise_std: float = CURRENT_NOISE_STD

    @property
    def T_s(self) -> float:
        """Speed-loop period T_s = n_c T_c (s)."""
        return self.n_c * self.T_c
