"""The MPC speed controllers of paper A: EMPSC (PDOB + explicit law), its online-QP oracle, and MPC-ESO.

All three solve the same mp-QP (:func:`services.control.empsc.build_empsc_problem`) at
σ = [d_x, x_d, x, ε, u_c1, u_c2] (40) and apply (38), i_q_ref = U*_0 − u_c*. They differ only in how σ
is formed and how the QP is solved:

- :class:`EMPSCController`: σ from the PDOB; the QP by any law σ ↦ z (the explicit law of
  ``services.explicit.solve(problem, outputs=APPLIED_OUTPUTS)``, or :class:`OnlineQP`).
- :class:`OnlineMPCController`: the same, with the QP solved by piqp every period; the correctness
  oracle of the explicit law.
- :class:`MPCESOController`: ε from a linear ESO; u_c1 = u_c2 = 0 pins u_c = 0, so the terminal term of
  (30) is constant and d_x does not matter (set to 0).

Every σ is checked against the law's parameter box first: outside it the controller raises
:class:`~services.control.empsc.SigmaOutOfRangeError` rather than extrapolate.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from services.explicit.online import PiqpQP
from services.explicit.problem import MPQP

from ._settings import (
    ESO_BANDWIDTH_HZ,
    ONLINE_QP_EPS,
    ONLINE_QP_MAX_ITER,
    POLISH_ACTIVE_SLACKS,
    POLISH_KKT_TOL,
)
from .base import SpeedSample
from .empsc import (
    APPLIED_OUTPUTS,
    SigmaOutOfRangeError,
    applied_current,
    build_empsc_problem,
    check_sigma,
)
from .eso import ExtendedStateObserver
from .params import PAPER_A, PaperAParameters
from .pdob import PDOB

#: A solution law σ ↦ z*(σ) (or its first entries [u_c*, U*_0, …]), None where it has no solution.
Law = Callable[[np.ndarray], np.ndarray | None]


class OnlineQP:
    """z*(σ) of an MPQP solved by piqp (services.explicit.online.PiqpQP), polished on its active set.

    An interior-point solution stays a little inside every constraint, so near a weakly active one
    it can be off by ~1e-6 even at tight tolerances (3e-5 seen along the flat u_c direction). The
    polish takes the rows piqp holds at nearly zero slack (POLISH_ACTIVE_SLACKS, smallest first) as
    equalities, solves that equality-constrained QP exactly, and keeps the first result that is
    primal feasible with non-negative multipliers, i.e. satisfies the KKT conditions of the
    inequality QP; otherwise piqp's own solution is returned.
    None when piqp does not report a solution.
    """

    def __init__(self, problem: MPQP) -> None:
        self.problem = problem
        self._qp = PiqpQP(problem, ONLINE_QP_EPS, ONLINE_QP_MAX_ITER, eps_duality_gap=ONLINE_QP_EPS)

    def __call__(self, sigma: np.ndarray) -> np.ndarray | None:
        """Solve at σ; the workspace (and the factorisation's structure) is reused between calls."""
        solved, z, c, h_u = self._qp.solve(sigma)
        return self._polish(z, c, h_u) if solved else None

    def _polish(self, z: np.ndarray, c: np.ndarray, h_u: np.ndarray) -> np.ndarray:
        p = self.problem
        slack = h_u - p.A @ z
        tried: set[tuple[int, ...]] = set()
        for threshold in POLISH_ACTIVE_SLACKS:
            active = tuple(np.flatnonzero(slack <= threshold))
            if active in tried:
                continue
            tried.add(active)
            polished = self._kkt_point(list(active), c, h_u)
            if polished is not None:
                return polished
        return z

    def _kkt_point(self, active: list[int], c: np.ndarray, h_u: np.ndarray) -> np.ndarray | None:
        """The minimiser with ``active`` rows as equalities, if it is the QP's KKT point; else None."""
        p = self.problem
        G = p.A[active]
        n, m = p.nz, len(active)
        kkt = np.block([[p.H, G.T], [G, np.zeros((m, m))]])
        try:
            solution = np.linalg.solve(kkt, np.r_[-c, h_u[active]])
        except np.linalg.LinAlgError:  # dependent active rows (LICQ fails)
            return None
        z_polished, multipliers = solution[:n], solution[n:]
        feasible = np.all(p.A @ z_polished <= h_u + POLISH_KKT_TOL)
        return z_polished if feasible and np.all(multipliers >= -POLISH_KKT_TOL) else None


class _MPCSpeedController:
    """Forms σ each period, checks it, evaluates the law and applies (38).

    ``_solve`` is the hook a subclass may override to change what happens at a σ outside the box
    (the runtime's saturating EMPSC does).
    """

    def __init__(self, law: Law, problem: MPQP, params: PaperAParameters) -> None:
        self.law = law
        self.problem = problem
        self.params = params
        self.T_s = params.T_s
        self.last_sigma: np.ndarray | None = None
        self.last_z: np.ndarray | None = None

    def _solve(self, sigma: np.ndarray) -> tuple[float, float]:
        """(u_c*, i_q_ref) at σ."""
        check_sigma(self.problem, sigma)
        z = self.law(sigma)
        if z is None:
            raise SigmaOutOfRangeError(
                f"the law has no solution at σ = {np.array2string(sigma, precision=6)}, inside its box: "
                "a hole in the explicit partition, or the online solver did not converge"
            )
        self.last_sigma, self.last_z = sigma, np.asarray(z, dtype=float)
        # the QP meets the current limits to its tolerance; the clip makes them exact for the drive
        i_q_ref = min(max(applied_current(self.last_z), self.params.i_q_min), self.params.i_q_max)
        return float(self.last_z[0]), i_q_ref


class EMPSCController(_MPCSpeedController):
    """Paper A's EMPSC: PDOB (Section III) + the mp-QP (37) solved by ``law``; a SpeedController.

    Parameters
    ----------
    law: σ ↦ z*(σ), e.g. ``services.explicit.solve(problem, outputs=APPLIED_OUTPUTS)`` or OnlineQP.
    problem: the mp-QP the law solves (its box is checked before every call).
    params: paper A's parameters; harmonics: PDOB orders (default params.harmonics).
    current_weight: w of the PDOB's carried current (24') (default: from params' current loop).
    """

    def __init__(
        self,
        law: Law,
        problem: MPQP,
        params: PaperAParameters = PAPER_A,
        harmonics: tuple[int, ...] | None = None,
        current_weight: float | None = None,
    ) -> None:
        super().__init__(law, problem, params)
        self.pdob = PDOB(params, harmonics, current_weight)

    @classmethod
    def explicit(
        cls,
        params: PaperAParameters = PAPER_A,
        N_p: int | None = None,
        harmonics: tuple[int, ...] | None = None,
    ) -> EMPSCController:
        """Build the mp-QP and compile it with services.explicit.solve (applied outputs only)."""
        from services.explicit import solve  # the compiler core is only needed for this constructor

        problem = build_empsc_problem(params, N_p)
        # EMPSCController, not cls: a subclass (the online oracle) has its own constructor
        return EMPSCController(solve(problem, outputs=APPLIED_OUTPUTS), problem, params, harmonics)

    def reset(self) -> None:
        """Reset the PDOB."""
        self.pdob.reset()
        self.last_sigma = self.last_z = None

    def update(self, sample: SpeedSample, omega_ref: float) -> float:
        """Table 1, steps 2–5: PDOB update (14), σ (40), the law, i_q_ref (38)."""
        estimate = self.pdob.observe(sample.omega_m, sample.theta_e, sample.i_q)
        sigma = np.array([
            estimate.d_x, omega_ref, sample.omega_m, estimate.epsilon, estimate.u_c1, estimate.u_c2,
        ])
        u_c, i_q_ref = self._solve(sigma)
        self.pdob.apply(u_c)
        return i_q_ref


class OnlineMPCController(EMPSCController):
    """EMPSC with the QP solved online by piqp every period: the oracle of the explicit law."""

    def __init__(
        self,
        params: PaperAParameters = PAPER_A,
        N_p: int | None = None,
        harmonics: tuple[int, ...] | None = None,
    ) -> None:
        problem = build_empsc_problem(params, N_p)
        super().__init__(OnlineQP(problem), problem, params, harmonics)


class MPCESOController(_MPCSpeedController):
    """MPC-ESO baseline: the same MPC fed with ε = T_s d̂ from a linear ESO (:mod:`.eso`); u_c ≡ 0.

    Parameters
    ----------
    params, N_p: as for the EMPSC.
    law: σ ↦ z*(σ) for the same problem; by default the QP is solved online by piqp.
    bandwidth_hz: ESO bandwidth ω_o / 2π.
    """

    def __init__(
        self,
        params: PaperAParameters = PAPER_A,
        N_p: int | None = None,
        law: Law | None = None,
        bandwidth_hz: float = ESO_BANDWIDTH_HZ,
    ) -> None:
        problem = build_empsc_problem(params, N_p)
        super().__init__(OnlineQP(problem) if law is None else law, problem, params)
        self.eso = ExtendedStateObserver(params, bandwidth_hz)

    def reset(self) -> None:
        """Reset the ESO."""
        self.eso.reset()
        self.last_sigma = self.last_z = None

    def update(self, sample: SpeedSample, omega_ref: float) -> float:
        """ESO correction, σ = [0, x_d, x, T_s d̂, 0, 0], the law, i_q_ref = U*_0."""
        d_hat = self.eso.update(sample.omega_m, sample.i_q)
        sigma = np.array([0.0, omega_ref, sample.omega_m, self.params.T_s * d_hat, 0.0, 0.0])
        return self._solve(sigma)[1]
