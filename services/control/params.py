"""Paper A's parameters in one place: the drive of Table 2 and the controller gains of Table 3.

Every controller of this package takes a :class:`PaperAParameters`; the names follow the paper
(K_ρ → ``K_rho``, κ1 → ``kappa1``, N_p → ``N_p`` …). SI units throughout: speeds in rad/s,
currents in A, torques in Nm, times in s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

# τ_rated = 30 W / (3000 rpm in rad/s) ≈ 0.0955 Nm, the reference of the torque ripple factor (43);
# named once, with the drive it belongs to.
from services.plants import TAU_RATED, PMSMParams

__all__ = ["PAPER_A", "RPM_PER_RAD_S", "TAU_RATED", "TUNED_EMPSC", "PaperAParameters"]

# The machine values are the drive's own (services.plants.PMSMParams), so the controllers' model and
# the emulated drive cannot drift apart. Its F is 6e-5 Nm·s/rad, not Table 2's 6e-4: PMSMParams
# shows that with 6e-4 the drive could not reach 3000 rpm nor hold 0.1 Nm at 2000 rpm.
_MACHINE = PMSMParams()
#: rpm per rad/s, for the report-facing metrics only (inside, speed is rad/s).
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


@dataclass(frozen=True)
class PaperAParameters:
    """The PMSM drive (Table 2), the loop timing (Section V) and the EMPSC/PDOB gains (Table 3).

    Machine entries default to services.plants.PMSMParams (Table 2, with F corrected there).

    Attributes
    ----------
    P_rated, V_dc, n_rated_rpm: rated power (W), DC bus (V) and rated speed (rpm).
    i_q_max: current limit (A); the speed loop clamps i_q_ref to ±i_q_max, (36).
    p: pole pairs.
    K_t: torque constant (Nm/A), T_E = K_t i_q (4).
    R_s, L_d, L_q: stator resistance (Ω) and inductances (H).
    J, F: inertia (kg·m²) and viscous friction (Nm·s/rad) of the mechanics (2).
    T_s: speed-loop period (s); T_s_current: current-loop period (s).
    K_rho, kappa1, kappa2: PDOB gains, (14) and the margin κ1 ≤ K_x ≤ κ2 of (21).
    harmonics: electrical orders n the PDOB estimates (Appendix A: 2, 6, 12).
    N_p: prediction horizon; q_weight, r_weight: Q = q_weight·I, R = r_weight·I of (29).
    pi_cutoff_hz: cut-off of the PI speed loop tuned by pole-zero cancellation (Section V-B).
    current_bandwidth_hz: bandwidth of the inner PI current loops.
    """

    P_rated: float = 30.0
    V_dc: float = _MACHINE.u_DC
    n_rated_rpm: float = 3000.0
    i_q_max: float = _MACHINE.i_max
    p: int = _MACHINE.p
    K_t: float = _MACHINE.K_t
    R_s: float = _MACHINE.R_s
    L_d: float = _MACHINE.L_d
    L_q: float = _MACHINE.L_q
    J: float = _MACHINE.J
    F: float = _MACHINE.F
    T_s: float = 0.5e-3
    T_s_current: float = 50e-6
    K_rho: float = 25.0
    kappa1: float = 5.0
    kappa2: float = 30.0
    harmonics: tuple[int, ...] = (2, 6, 12)
    N_p: int = 8
    q_weight: float = 1.0
    r_weight: float = 0.01
    pi_cutoff_hz: float = 125.0
    current_bandwidth_hz: float = 1000.0

    @property
    def a(self) -> float:
        """a = −F/J of the speed model (6)."""
        return -self.F / self.J

    @property
    def b(self) -> float:
        """b = K_t/J of the speed model (6)."""
        return self.K_t / self.J

    @property
    def A(self) -> float:
        """A = 1 + a T_s, forward-Euler discretisation (24)."""
        return 1.0 + self.a * self.T_s

    @property
    def B(self) -> float:
        """B = b T_s, forward-Euler discretisation (24)."""
        return self.b * self.T_s

    @property
    def psi_f(self) -> float:
        """Permanent-magnet flux linkage ψ_f = K_t / (1.5 p), from (4)."""
        return self.K_t / (1.5 * self.p)

    @property
    def i_q_min(self) -> float:
        """Lower current limit of (36), −i_q_max."""
        return -self.i_q_max

    @property
    def omega_rated(self) -> float:
        """Rated mechanical speed (rad/s)."""
        return self.n_rated_rpm / RPM_PER_RAD_S


#: The values of Tables 2 and 3.
PAPER_A = PaperAParameters()

#: The tuned PDOB's orders: the 1st (the current sensors' offset, the largest torque order a 2 kHz
#: speed loop can still act on at 2000 rpm) and the 2nd. Paper A's 6th and 12th are dropped: at 2000
#: and 3000 rpm they sit at or above the loop's 1 kHz Nyquist frequency, and at 300 rpm (150 and
#: 300 Hz) the lag of the FOAW speed estimate turns their adaptation unstable; the orders table of
#: tests/benchmarks/bench_empsc_tuning.py measures both.
TUNED_HARMONICS = (1, 2)
#: R = r_weight·I of the tuned EMPSC, chosen once on the 2000 rpm calibration scenario and then used
#: at every speed: the smallest R of the sweep of tests/benchmarks/bench_empsc_tuning.py (the README
#: gives its table) whose step from standstill has no overshoot (true speed ≤ 1 rpm above the
#: reference). Smaller R raises the loop's gain on the quantised FOAW speed: R = 0.01 (paper A) gives
#: 6.5 A·s/rad, 1.5 times the PI's K_p, and the loop chatters; larger R lowers the ripple further but
#: lets a load pull the speed down further (the sweep's dip column).
TUNED_R_WEIGHT = 0.2
#: Our EMPSC: paper A's parameters but for R and the PDOB's orders (see the two constants above).
TUNED_EMPSC = dataclasses.replace(PAPER_A, r_weight=TUNED_R_WEIGHT, harmonics=TUNED_HARMONICS)
