r"""The periodic disturbance observer (PDOB) of paper A, Section III, made self-consistent.

Model
-----
The speed model (10) is ẋ = a x + b u + fᵀρ with x = ω_m, u = i_q, a = −F/J, b = K_t/J and the
lumped disturbance d = fᵀρ of (8). We write the regressor without the factor 1/J,

    φ = J f = [1, sin n₁θ_e, cos n₁θ_e, …, sin n_Hθ_e, cos n_Hθ_e]ᵀ,   ρ_J = ρ / J   (rad/s²),

so d = φᵀρ_J. Every equation of Section III holds verbatim with (f, ρ) → (φ, ρ_J), but the gain K_ρ
of (14) does not survive the change of scale: the adaptation rate is K_ρ|f|². With the 1/J of (9),
K_ρ|f|² T_s = 25 · 4/J² · 0.5 ms ≈ 4·10⁵, a forward-Euler update that diverges at once; with φ,
K_ρ|φ|² T_s ≤ 25 · (1 + N_H) · 0.5 ms = 0.05. Table 3's K_ρ = 25 is therefore read as the gain on
the normalised regressor φ. The estimate is reported in the paper's units too: ρ̂ = J ρ̂_J
(−T̂_L, k̂_n^s, k̂_n^c in Nm).

Observer form and the sign of u_c
---------------------------------
Paper A's (11) writes b(u − u_c) while (25), (31), (33) and the applied control (38) all use
ū = u + u_c: the MPC optimises ū (its U) and u_c, and applies u = ū − u_c. We keep ū = u + u_c, so
the observer predicts with the same input as the MPC's first prediction step. Of the two forms,
a·x (measured speed, as in (11)) and a·x̂, we take **a·x**:

    dx̂/dt = a x + b ū + φᵀρ̂_J,      ū = u + u_c.                                     (11')

It is the form the error dynamics (13) and the Lyapunov argument (18)–(20) are written for, it
matches the one-step prediction (25) (whose right-hand side uses the measured x(k)), and its error
dynamics do not depend on a, so a friction mismatch does not enter them. With e_x = x − x̂ and
e_ρ = ρ_J − ρ̂_J:

    ė_x = −b u_c + φᵀe_ρ.                                                            (13')

The update law (14)–(15) gives, for constant ρ, ė_ρ = −K_ρ φφᵀe_ρ − φ e_x (16). With
V = ½e_ρᵀe_ρ + ½e_x² (17):

    V̇ = −K_ρ (φᵀe_ρ)² − e_ρᵀφ e_x + e_x(−b u_c + φᵀe_ρ) = −K_ρ (φᵀe_ρ)² − b e_x u_c.   (18')

So u_c = b⁻¹ K_x e_x with K_x > 0 (19') gives V̇ = −K_ρ(φᵀe_ρ)² − K_x e_x² ≤ 0 (20). (The a·x̂ form
would add a e_x² to (18') and need u_c = b⁻¹(K_x + a)e_x: that is where the "+a" of (21) comes from.
With a·x there is no such term.)

Bounds (21)–(22) for this form
------------------------------
For κ1 ≤ K_x ≤ κ2 and b > 0, u_c = b⁻¹K_x e_x lies between b⁻¹κ1 e_x and b⁻¹κ2 e_x, in an order
that depends on the sign of e_x:

    e_x ≥ 0:  b⁻¹κ1 e_x ≤ u_c ≤ b⁻¹κ2 e_x,
    e_x < 0:  b⁻¹κ2 e_x ≤ u_c ≤ b⁻¹κ1 e_x,                                          (21')

so the smaller bound u_c1 and the larger u_c2 of (22) are

    u_c1 = b⁻¹ min(κ1 e_x, κ2 e_x),     u_c2 = b⁻¹ max(κ1 e_x, κ2 e_x),                 (22')

and every u_c in [u_c1, u_c2] (23) is (19') for some K_x ∈ [κ1, κ2], hence keeps V̇ ≤ 0.

Discretisation (forward Euler, A = 1 + aT_s, B = bT_s)
-------------------------------------------------------
With φ held over each period, the K_ρ ḟ x term of (15) is the jump K_ρ(φ(k) − φ(k−1))x(k) of K_ρφx
in (14), and the auxiliary ξ cancels out of ρ̂_J(k) − ρ̂_J(k−1). What is left needs only measured
increments, no derivative:

    ρ̂_J(k+1) = ρ̂_J(k) + K_ρ φ(k)[x(k+1) − A x(k) − B u(k) − T_s φ(k)ᵀρ̂_J(k)] + T_s φ(k) e_x(k),
    x̂(k+1)  = x̂(k) + T_s[a x(k) + b ū(k) + φ(k)ᵀρ̂_J(k)].

On the Euler plant (24), x(k+1) − A x − B u = T_s φᵀρ_J, so the bracket is T_s φᵀe_ρ and the errors obey

    e_ρ(k+1) = e_ρ − T_s φ(K_ρ s + e_x),     e_x(k+1) = e_x + T_s(s − K_x e_x),     s = φᵀe_ρ,

    ΔV = −T_s(K_ρ s² + K_x e_x²) + ½T_s²[|φ|²(K_ρ s + e_x)² + (s − K_x e_x)²].

With |φ|² = 1 + N_H = 4 (three harmonics), K_ρ = 25, κ1 = 5 ≤ K_x ≤ κ2 = 30 and T_s = 0.5 ms, the
second term is at most T_s(1.25 s² + 0.45 e_x²) and the first at most −T_s(25 s² + 5 e_x²): V decreases
at every step, for any choice of u_c within (23).

Limits of the sampled regressor
-------------------------------
φ(k) is sampled at 1/T_s = 2 kHz, so an order n whose frequency n f_e lies above the 1 kHz Nyquist
frequency aliases. At 2000 rpm (f_e = 166.7 Hz) the 12th order is at 2 kHz itself: sin 12θ_e and
cos 12θ_e are constant from sample to sample and indistinguishable from the load entry; at 3000 rpm
the 6th (1.5 kHz) aliases onto the 2nd (500 Hz). The sum φᵀρ̂ at the samples, which is all the MPC
uses, still converges; the split between the aliased entries does not, and with measurement noise it
wanders. The Lyapunov argument above is for the model (24) with the true speed; it says nothing about
a measured speed that lags (FOAW) or a current that lags its reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import PAPER_A, PaperAParameters


def regressor(theta_e: float, harmonics: tuple[int, ...]) -> np.ndarray:
    """φ = J f = [1, sin n θ_e, cos n θ_e for n in harmonics], the normalised regressor of (8)–(9)."""
    orders = np.asarray(harmonics, dtype=float) * theta_e
    phi = np.empty(1 + 2 * len(harmonics))
    phi[0] = 1.0
    phi[1::2] = np.sin(orders)
    phi[2::2] = np.cos(orders)
    return phi


def compensation_bounds(e_x: float, b: float, kappa1: float, kappa2: float) -> tuple[float, float]:
    """(u_c1, u_c2) of (22'): u_c1 = b⁻¹min(κ1e_x, κ2e_x) ≤ u_c2 = b⁻¹max(κ1e_x, κ2e_x)."""
    low, high = kappa1 * e_x / b, kappa2 * e_x / b
    return (low, high) if low <= high else (high, low)


@dataclass(frozen=True)
class PDOBEstimate:
    """What the PDOB hands to the MPC at period k.

    Attributes
    ----------
    e_x: observation error x(k) − x̂(k) (rad/s).
    u_c1, u_c2: bounds (22') on the compensation u_c (A).
    epsilon: ε(k) = T_s φ(k)ᵀρ̂_J(k), the disturbance's one-period effect on the speed (rad/s), (27).
    d_x: the model mismatch (34), T_s φ(k)ᵀρ̂_J(k) − x(k) + A x(k−1) + B u(k−1) (rad/s); 0 at k = 0.
    rho_hat: ρ̂ = J ρ̂_J in the paper's units, [−T̂_L, k̂^s, k̂^c, …] (Nm).
    """

    e_x: float
    u_c1: float
    u_c2: float
    epsilon: float
    d_x: float
    rho_hat: np.ndarray


class PDOB:
    """Periodic disturbance observer, discretised as in the module docstring.

    Each period: :meth:`observe` with the measured speed and angle, then :meth:`apply` with the
    current u(k) actually commanded and the compensation u_c(k) chosen (by the MPC, or by (19')).
    u is the speed loop's command i_q_ref, as in (24) and (34): it is what the current loop holds
    over the period, whereas the measured i_q is one instantaneous sample of it.
    """

    def __init__(self, params: PaperAParameters = PAPER_A, harmonics: tuple[int, ...] | None = None) -> None:
        self.params = params
        self.harmonics = tuple(params.harmonics if harmonics is None else harmonics)
        self.reset()

    def reset(self) -> None:
        """Back to ρ̂ = 0 and no history; the next :meth:`observe` starts x̂ at the measured speed."""
        self._rho_J = np.zeros(1 + 2 * len(self.harmonics))
        self._x_hat: float | None = None
        self._previous: tuple[float, float, np.ndarray, float] | None = None  # x, u, φ, e_x at k−1
        self._pending: tuple[float, np.ndarray, float] | None = None  # x, φ, e_x at k, awaiting u

    @property
    def rho_hat(self) -> np.ndarray:
        """ρ̂ in the paper's units (Nm): [−T̂_L, k̂_n^s, k̂_n^c, …]."""
        return self.params.J * self._rho_J

    def observe(self, x: float, theta_e: float) -> PDOBEstimate:
        """Period k: update ρ̂_J with x(k), then return e_x(k), the bounds (22'), ε(k) and d_x(k)."""
        p = self.params
        if self._pending is not None:
            raise RuntimeError("PDOB.apply() must follow every observe() before the next observe()")
        phi = regressor(theta_e, self.harmonics)
        if self._previous is None:
            self._x_hat = x
            d_x_increment = None
        else:
            x_prev, u_prev, phi_prev, e_x_prev = self._previous
            d_x_increment = x - p.A * x_prev - p.B * u_prev  # T_s φᵀρ_J on the model (24)
            innovation = d_x_increment - p.T_s * phi_prev @ self._rho_J
            self._rho_J = self._rho_J + p.K_rho * phi_prev * innovation + p.T_s * phi_prev * e_x_prev
        e_x = x - self._x_hat
        epsilon = p.T_s * float(phi @ self._rho_J)
        d_x = 0.0 if d_x_increment is None else epsilon - d_x_increment
        u_c1, u_c2 = compensation_bounds(e_x, p.b, p.kappa1, p.kappa2)
        self._pending = (x, phi, e_x)
        return PDOBEstimate(e_x=e_x, u_c1=u_c1, u_c2=u_c2, epsilon=epsilon, d_x=d_x, rho_hat=self.rho_hat)

    def apply(self, u: float, u_c: float) -> None:
        """Period k: record the commanded current u(k) and the compensation u_c(k); predict x̂(k+1)."""
        if self._pending is None:
            raise RuntimeError("PDOB.apply() needs a preceding observe()")
        p = self.params
        x, phi, e_x = self._pending
        self._x_hat = self._x_hat + p.T_s * (p.a * x + p.b * (u + u_c) + float(phi @ self._rho_J))
        self._previous = (x, u, phi, e_x)
        self._pending = None
