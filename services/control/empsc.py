r"""Paper A's EMPSC problem (35)–(40) as an mp-QP over σ = [d_x, x_d, x, ε, u_c1, u_c2].

Prediction model (27)–(28)
--------------------------
With ε = F(k)ᵀρ̂ held over the horizon, the predictions x(k+i|k) = A x(k+i−1|k) + B ū(k+i−1) + ε stack
into X = H x + Φ_u U + Φ_ε ε, with H_i = Aⁱ, (Φ_u)_ij = A^{i−j} B for j ≤ i (0 above the diagonal)
and (Φ_ε)_i = Σ_{j<i} Aʲ (rows i = 1 … N_p; columns j = 1 … N_p).

Cost (30)–(35), rebuilt
-----------------------
J = J_c + (x(k+1) − x(k+1|k))², and by (33) x(k+1|k) − x(k+1) = B u_c + d_x, so with X_d = 1 x_d,

    J = (B u_c + d_x)² + (X_d − X)ᵀQ(X_d − X) + UᵀRU
      = B²u_c² + 2B d_x u_c + Uᵀ(Φ_uᵀQΦ_u + R)U + 2(H x + Φ_ε ε − 1 x_d)ᵀQΦ_u U + C,

    C = d_x² + (H x + Φ_ε ε − 1 x_d)ᵀ Q (H x + Φ_ε ε − 1 x_d),

which is (35). Written as ½zᵀQ̄z + σᵀh̄ᵀz with z = [u_c, U]:

    Q̄ = 2 [[B², 0], [0, Φ_uᵀQΦ_u + R]],
    h̄ᵀ = [[2B, 0, 0, 0, 0, 0],
          [0, −2Φ_uᵀQ1, 2Φ_uᵀQH, 2Φ_uᵀQΦ_ε, 0, 0]]        (rows: u_c, then U),

so both the R block and the u_c row of h̄ carry the factor 2 that Appendix B drops. Here h̄ᵀ is the
MPQP's F, H its H = Q̄, and f = 0.

Constraints (36)–(37)
---------------------
The applied current u(k+i) = U_i − u_c (38) stays within the limits, i_q_min ≤ U_i − u_c ≤ i_q_max for
i = 0 … N_p−1 (Appendix B's G_1, W_1), and u_c1 ≤ u_c ≤ u_c2 (G_2, M_2).

Parameter set (the box of σ)
----------------------------
The explicit law exists only where it was computed, so the box must contain every σ the scenarios
produce (0 … 3000 rpm steps, loads up to the current limit), and a σ outside it is an error
(:func:`check_sigma`), never extrapolated:

- x_d and x: ±SPEED_MARGIN·ω_rated (±3600 rpm), so the rated speed, the overshoot and the measured
  speed's noise at standstill all fit, in either direction.
- ε: ±EPSILON_MARGIN·T_s K_t i_q_max / J, EPSILON_MARGIN = 2: twice the one-period speed change that
  the drive's largest torque K_t i_q_max produces; a load beyond it could not be held anyway.
- d_x: ±D_X_MARGIN·(ε bound), D_X_MARGIN = 4. d_x is the one-period prediction error (34): the
  disturbance error plus the measured speed's one-period noise, hence the wider range.
- u_c1, u_c2: ±i_q_max: the compensation may at most spend the whole current range;
  with κ2 = 30 this is an observer error e_x of 39 rad/s (375 rpm). A_θ adds u_c1 ≤ u_c2.

The QP is feasible on the whole parameter set: any u_c in [u_c1, u_c2] with U_i = u_c is feasible.

Measured coverage: over 3 s steps to 300, 1200, 2000 and 3000 rpm and a 0.1 Nm load at 2000 rpm on
the drive emulator (services.plants.PMSMDrive, FOAW speed), EMPSC and MPC-ESO reached at most 28 % of
the d_x range, 71 % of the ε range (EMPSC at 300 rpm), 44 % of the u_c range and 84 % of the speed
range (3000 rpm and its overshoot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from services.explicit.problem import MPQP

from ._settings import D_X_MARGIN, EPSILON_MARGIN, SPEED_MARGIN
from .params import PAPER_A, PaperAParameters

#: Names of the entries of σ, paper A (40).
SIGMA_NAMES = ("d_x", "x_d", "x", "epsilon", "u_c1", "u_c2")
#: Indices of z = [u_c, U_0, …] that the controller applies: u_c* and U*_0 give (38).
APPLIED_OUTPUTS = (0, 1)


class SigmaOutOfRangeError(ValueError):
    """σ left the parameter box the explicit law was computed over."""


@dataclass(frozen=True)
class SigmaBox:
    """Bounds of σ: |d_x| ≤ d_x, |x_d|, |x| ≤ omega, |ε| ≤ epsilon, |u_c1|, |u_c2| ≤ u_c."""

    d_x: float
    omega: float
    epsilon: float
    u_c: float

    @classmethod
    def for_drive(cls, params: PaperAParameters = PAPER_A) -> SigmaBox:
        """The box of the module docstring for these drive parameters."""
        epsilon = EPSILON_MARGIN * params.T_s * params.K_t * params.i_q_max / params.J
        return cls(
            d_x=D_X_MARGIN * epsilon,
            omega=SPEED_MARGIN * params.omega_rated,
            epsilon=epsilon,
            u_c=params.i_q_max,
        )

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(θ_min, θ_max) in the order of SIGMA_NAMES."""
        high = np.array([self.d_x, self.omega, self.omega, self.epsilon, self.u_c, self.u_c])
        return -high, high


def prediction_matrices(A: float, B: float, N_p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, Φ_u, Φ_ε) of (28): X = H x + Φ_u U + Φ_ε ε, shapes (N_p,), (N_p, N_p), (N_p,)."""
    powers = A ** np.arange(N_p + 1)
    H = powers[1:]
    rows, cols = np.indices((N_p, N_p))
    Phi_u = np.where(cols <= rows, powers[np.clip(rows - cols, 0, None)] * B, 0.0)
    Phi_eps = np.cumsum(powers[:N_p])
    return H, Phi_u, Phi_eps


def build_empsc_problem(
    params: PaperAParameters = PAPER_A, N_p: int | None = None, box: SigmaBox | None = None
) -> MPQP:
    """The mp-QP (39) of paper A: minimise ½zᵀQ̄z + σᵀh̄ᵀz s.t. G z ≤ W + M σ, σ in the box.

    z = [u_c, U_0 … U_{N_p−1}] ∈ R^(N_p+1), σ = [d_x, x_d, x, ε, u_c1, u_c2]; Q = q_weight·I,
    R = r_weight·I. See the module docstring for the derivation and the box.
    """
    N_p = params.N_p if N_p is None else int(N_p)
    if N_p < 1:
        raise ValueError(f"the prediction horizon N_p must be at least 1, got {N_p}")
    box = SigmaBox.for_drive(params) if box is None else box
    A, B = params.A, params.B
    H_x, Phi_u, Phi_eps = prediction_matrices(A, B, N_p)
    Q = params.q_weight * np.eye(N_p)
    R = params.r_weight * np.eye(N_p)
    nz = N_p + 1

    Q_bar = np.zeros((nz, nz))
    Q_bar[0, 0] = 2.0 * B**2
    Q_bar[1:, 1:] = 2.0 * (Phi_u.T @ Q @ Phi_u + R)

    h_bar_T = np.zeros((nz, len(SIGMA_NAMES)))
    h_bar_T[0, 0] = 2.0 * B
    QPhi = Q @ Phi_u
    h_bar_T[1:, 1] = -2.0 * QPhi.T @ np.ones(N_p)
    h_bar_T[1:, 2] = 2.0 * QPhi.T @ H_x
    h_bar_T[1:, 3] = 2.0 * QPhi.T @ Phi_eps

    ones, eye = np.ones((N_p, 1)), np.eye(N_p)
    G = np.vstack([
        np.hstack([-ones, eye]),   # U_i − u_c ≤ i_q_max
        np.hstack([ones, -eye]),   # u_c − U_i ≤ −i_q_min
        np.r_[1.0, np.zeros(N_p)],  # u_c ≤ u_c2
        np.r_[-1.0, np.zeros(N_p)],  # −u_c ≤ −u_c1
    ])
    W = np.r_[np.full(N_p, params.i_q_max), np.full(N_p, -params.i_q_min), 0.0, 0.0]
    M = np.zeros((2 * N_p + 2, len(SIGMA_NAMES)))
    M[2 * N_p, 5] = 1.0
    M[2 * N_p + 1, 4] = -1.0

    theta_min, theta_max = box.bounds()
    return MPQP(
        H=Q_bar, f=np.zeros(nz), F=h_bar_T, A=G, b=W, B=M,
        theta_min=theta_min, theta_max=theta_max,
        A_theta=np.array([[0.0, 0.0, 0.0, 0.0, 1.0, -1.0]]), b_theta=np.zeros(1),
    )


@numba.njit(cache=True)
def outside_box(sigma: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether an entry of σ lies outside [lo, hi] (NaN counts as outside)."""
    for i in range(sigma.shape[0]):
        if not lo[i] <= sigma[i] <= hi[i]:
            return True
    return False


@numba.njit(cache=True)
def clip_to_box(sigma: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Clip σ onto [lo, hi] in place, the Euclidean projection onto the box; whether an entry moved."""
    moved = False
    for i in range(sigma.shape[0]):
        if sigma[i] < lo[i]:
            sigma[i], moved = lo[i], True
        elif sigma[i] > hi[i]:
            sigma[i], moved = hi[i], True
    return moved


def check_sigma(problem: MPQP, sigma: np.ndarray) -> None:
    """Raise SigmaOutOfRangeError naming each entry of σ outside the problem's box."""
    lo, hi = problem.theta_min, problem.theta_max
    # the compiled test runs every period; the message is built only for a σ that fails it
    if not outside_box(sigma, lo, hi):
        return
    outside = ~((sigma >= lo) & (sigma <= hi))
    bad = [
        f"{SIGMA_NAMES[i]} = {sigma[i]:.6g} not in [{lo[i]:.6g}, {hi[i]:.6g}]"
        for i in np.flatnonzero(outside)
    ]
    raise SigmaOutOfRangeError(
        "σ is outside the parameter box of the EMPSC law: " + "; ".join(bad)
        + " (widen SigmaBox, or the scenario leaves the drive's range)"
    )


def applied_current(z: np.ndarray) -> float:
    """(38): i_q_ref = U*_0 − u_c*, from z* or from its APPLIED_OUTPUTS [u_c*, U*_0]."""
    return float(z[1] - z[0])
