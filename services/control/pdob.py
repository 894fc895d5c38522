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

    ρ̂_J(k+1) = ρ̂_J(k) + K_ρ φ(k)[x(k+1) − A x(k) − B ī(k) − T_s φ(k)ᵀρ̂_J(k)] + T_s φ(k) e_x(k),
    x̂(k+1)  = x̂(k) + T_s[a x(k) + b(ī(k) + u_c(k)) + φ(k)ᵀρ̂_J(k)],

where ī(k) is the q current the machine carried over period k (next section). On the Euler plant
(24), x(k+1) − A x − B ī = T_s φᵀρ_J, so the bracket is T_s φᵀe_ρ and the errors obey

    e_ρ(k+1) = e_ρ − T_s φ(K_ρ s + e_x),     e_x(k+1) = e_x + T_s(s − K_x e_x),     s = φᵀe_ρ,

    ΔV = −T_s(K_ρ s² + K_x e_x²) + ½T_s²[|φ|²(K_ρ s + e_x)² + (s − K_x e_x)²].

With |φ|² = 1 + N_H ≤ 5 (up to four harmonics), K_ρ = 25, κ1 = 5 ≤ K_x ≤ κ2 = 30 and T_s = 0.5 ms,
the second term is at most T_s(1.6 s² + 0.45 e_x²) and the first at most −T_s(25 s² + 5 e_x²): V
decreases at every step, for any choice of u_c within (23).

The input u of (24): the current carried, not the current commanded
-------------------------------------------------------------------
Paper A's u in (24) and (34) is the speed loop's output i_q_ref, which assumes the current loop holds
i_q = i_q_ref over the whole period. It does not: the PI current loop (1000 Hz, one 50 µs computation
delay) needs about a third of the period to follow a step, and near the voltage limit it cannot follow
at all (accelerating through 1900 rpm on the drive emulator, i_q_ref = 6.5 A gives i_q ≈ 3.3 A, since
R_s i_q + ω_e ψ_f leaves no headroom on the 24 V bus). With u = i_q_ref the innovation reads the
missing 3.2 A as a load of K_t·3.2 A ≈ 0.2 Nm, and once the speed arrives that phantom load is fed
forward by the MPC: overshoot. The observer is therefore driven by an estimate ī(k) of the current
actually carried, from the two measured samples that bracket the period,

    ī(k) = (1 − w) i_q(k+1) + w i_q(k),                                                 (24')

with the weight w of :func:`carried_current_weight` for a first-order current loop of bandwidth ω_c
and delay T_d. The x̂ prediction is made with the same ī(k), so it is deferred to :meth:`PDOB.observe`
of period k+1, when i_q(k+1) is known. With an ideal current loop (w = 0, i_q(k+1) = u(k)) all of the
above is the paper's algorithm exactly.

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

import math
from typing import NamedTuple

import numba
import numpy as np

from .params import PAPER_A, PaperAParameters


@numba.njit(cache=True)
def regressor(theta_e: float, harmonics: tuple[int, ...] | np.ndarray) -> np.ndarray:
    """φ = J f = [1, sin n θ_e, cos n θ_e for n in harmonics], the normalised regressor of (8)–(9)."""
    phi = np.empty(1 + 2 * len(harmonics))
    phi[0] = 1.0
    for j, n in enumerate(harmonics):
        angle = n * theta_e
        phi[1 + 2 * j] = math.sin(angle)
        phi[2 + 2 * j] = math.cos(angle)
    return phi


@numba.njit(cache=True)
def compensation_bounds(e_x: float, b: float, kappa1: float, kappa2: float) -> tuple[float, float]:
    """(u_c1, u_c2) of (22'): u_c1 = b⁻¹min(κ1e_x, κ2e_x) ≤ u_c2 = b⁻¹max(κ1e_x, κ2e_x)."""
    low, high = kappa1 * e_x / b, kappa2 * e_x / b
    return (low, high) if low <= high else (high, low)


def carried_current_weight(T_s: float, delay: float, bandwidth_hz: float) -> float:
    r"""w of (24'): the weight of i_q(k) in the estimate of the current carried over period k.

    A first-order current loop of time constant τ = 1/(2π f_c) that starts answering a new reference
    u after a delay T_d carries i(t) = i₀ for t < T_d and u + (i₀ − u)e^{−(t−T_d)/τ} after, so with
    r = e^{−(T_s−T_d)/τ} the period's end sample is i₁ = u + (i₀ − u) r and its mean is
    ī = u + (i₀ − u) g, g = [T_d + τ(1 − r)] / T_s. Eliminating u: ī = (1 − w) i₁ + w i₀ with
    w = (g − r)/(1 − r). An ideal loop (T_d = 0, τ → 0) gives w = 0: the end sample is the mean.
    """
    if bandwidth_hz == float("inf"):
        return delay / T_s
    tau = 1.0 / (2.0 * np.pi * bandwidth_hz)
    r = float(np.exp(-(T_s - delay) / tau))
    g = (delay + tau * (1.0 - r)) / T_s
    return (g - r) / (1.0 - r)


def drive_current_weight(params: PaperAParameters) -> float:
    """w of (24') for the drive's current loop in ``params`` (bandwidth, one T_s_current of delay)."""
    return carried_current_weight(params.T_s, params.T_s_current, params.current_bandwidth_hz)


@numba.njit(cache=True)
def carried_current(i_q_end: float, i_q_start: float, weight: float) -> float:
    """ī of (24'): the q current carried over a period, from its end and start samples (A)."""
    return (1.0 - weight) * i_q_end + weight * i_q_start


# Slots of the observer's memory array (PDOB._memory): whether period k−1 was observed, x̂(k), and
# x(k−1), i_q(k−1), e_x(k−1); φ(k−1) is an array of its own.
_STARTED, _X_HAT, _X_PREV, _I_Q_PREV, _E_X_PREV = range(5)
_MEMORY_SLOTS = 5


@numba.njit(cache=True)
def _observe(
    memory: np.ndarray,
    phi_prev: np.ndarray,
    rho_J: np.ndarray,
    harmonics: np.ndarray,
    coefficients: np.ndarray,
    u_c_prev: float,
    x: float,
    theta_e: float,
    i_q: float,
) -> tuple[float, float, float, float, float, np.ndarray]:
    """One :meth:`PDOB.observe`: (e_x, u_c1, u_c2, ε, d_x, ρ̂_J(k)) of period k; ``memory`` and
    ``phi_prev`` then hold period k for the next call, ``rho_J`` (ρ̂_J(k−1)) is left as it was.

    ``coefficients`` = (T_s, a, b, A, B, K_ρ, κ1, κ2, w). The operations and their order are those of
    the vector equations of the module docstring, and the dot products are BLAS's as in numpy, so the
    results are numpy's bit for bit (tests/control/test_pdob.py).
    """
    T_s, a, b, A, B, K_rho, kappa1, kappa2, weight = coefficients
    phi = regressor(theta_e, harmonics)
    d_x_increment = 0.0
    if memory[_STARTED] == 0.0:
        memory[_X_HAT] = x
    else:
        x_prev, i_q_prev, e_x_prev = memory[_X_PREV], memory[_I_Q_PREV], memory[_E_X_PREV]
        carried = carried_current(i_q, i_q_prev, weight)
        memory[_X_HAT] = memory[_X_HAT] + T_s * (
            a * x_prev + b * (carried + u_c_prev) + np.dot(phi_prev, rho_J))
        d_x_increment = x - A * x_prev - B * carried  # T_s φᵀρ_J on the model (24)
        T_s_phi = T_s * phi_prev
        innovation = d_x_increment - np.dot(T_s_phi, rho_J)
        rho_J = rho_J + K_rho * phi_prev * innovation + T_s_phi * e_x_prev
    e_x = x - memory[_X_HAT]
    epsilon = T_s * np.dot(phi, rho_J)
    d_x = epsilon - d_x_increment if memory[_STARTED] != 0.0 else 0.0
    u_c1, u_c2 = compensation_bounds(e_x, b, kappa1, kappa2)
    memory[_STARTED] = 1.0
    memory[_X_PREV], memory[_I_Q_PREV], memory[_E_X_PREV] = x, i_q, e_x
    phi_prev[:] = phi
    return e_x, u_c1, u_c2, epsilon, d_x, rho_J


class PDOBEstimate(NamedTuple):
    """What the PDOB hands to the MPC at period k.

    Attributes
    ----------
    e_x: observation error x(k) − x̂(k) (rad/s).
    u_c1, u_c2: bounds (22') on the compensation u_c (A).
    epsilon: ε(k) = T_s φ(k)ᵀρ̂_J(k), the disturbance's one-period effect on the speed (rad/s), (27).
    d_x: the model mismatch (34), T_s φ(k)ᵀρ̂_J(k) − x(k) + A x(k−1) + B ī(k−1) (rad/s); 0 at k = 0.
    rho_J: ρ̂_J(k) = ρ̂ / J (rad/s²; the observer's own array, replaced, never changed, at each update);
    J: the inertia (kg·m²) that scales it to ρ̂.
    """

    e_x: float
    u_c1: float
    u_c2: float
    epsilon: float
    d_x: float
    rho_J: np.ndarray
    J: float

    @property
    def rho_hat(self) -> np.ndarray:
        """ρ̂ = J ρ̂_J in the paper's units, [−T̂_L, k̂^s, k̂^c, …] (Nm)."""
        return self.J * self.rho_J


class PDOB:
    """Periodic disturbance observer, discretised as in the module docstring.

    Each period: :meth:`observe` with the measured speed, angle and q current, then :meth:`apply` with
    the compensation u_c(k) chosen (by the MPC, or by (19')). The current carried over the period
    that just ended is estimated from the measured i_q by (24'), with ``current_weight`` w
    (default: :func:`drive_current_weight` of ``params``).

    :meth:`observe` runs every speed period, where the per-call overhead of numpy and of Python's
    frames on 5-entry vectors outweighs the arithmetic, so one compiled function (``_observe``) does
    the whole update on the observer's arrays. The results are bit for bit those of the vector form.
    """

    def __init__(
        self,
        params: PaperAParameters = PAPER_A,
        harmonics: tuple[int, ...] | None = None,
        current_weight: float | None = None,
    ) -> None:
        self.params = params
        self.harmonics = tuple(params.harmonics if harmonics is None else harmonics)
        self.current_weight = (
            drive_current_weight(params) if current_weight is None else float(current_weight)
        )
        self._harmonics = np.array(self.harmonics, dtype=np.int64)
        self._coefficients = np.array([
            params.T_s, params.a, params.b, params.A, params.B, params.K_rho, params.kappa1,
            params.kappa2, self.current_weight,
        ])
        self._J = params.J
        self.reset()

    def reset(self) -> None:
        """Back to ρ̂ = 0 and no history; the next :meth:`observe` starts x̂ at the measured speed."""
        self._rho_J = np.zeros(1 + 2 * len(self.harmonics))
        self._memory = np.zeros(_MEMORY_SLOTS)
        self._phi_prev = np.zeros_like(self._rho_J)
        self._u_c = 0.0  # u_c(k−1)
        self._pending = False  # observe() ran, apply() not yet

    @property
    def rho_hat(self) -> np.ndarray:
        """ρ̂ in the paper's units (Nm): [−T̂_L, k̂_n^s, k̂_n^c, …]."""
        return self._J * self._rho_J

    def observe(self, x: float, theta_e: float, i_q: float) -> PDOBEstimate:
        """Period k: update x̂ and ρ̂_J with x(k), θ_e(k), i_q(k); return e_x(k), (22'), ε(k) and d_x(k)."""
        if self._pending:
            raise RuntimeError("PDOB.apply() must follow every observe() before the next observe()")
        e_x, u_c1, u_c2, epsilon, d_x, self._rho_J = _observe(
            self._memory, self._phi_prev, self._rho_J, self._harmonics, self._coefficients, self._u_c,
            x, theta_e, i_q,
        )
        self._pending = True
        return PDOBEstimate(e_x, u_c1, u_c2, epsilon, d_x, self._rho_J, self._J)

    def apply(self, u_c: float) -> None:
        """Period k: record the compensation u_c(k) the MPC chose (x̂(k+1) follows at the next observe)."""
        if not self._pending:
            raise RuntimeError("PDOB.apply() needs a preceding observe()")
        self._u_c = u_c
        self._pending = False
