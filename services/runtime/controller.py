"""The controller the runtime runs, built from a verified artefact alone.

``law.json`` gives the explicit law (:meth:`services.explicit.ExplicitLaw.from_dict`, which carries
its mp-QP and so the box of σ); ``runtime.json`` gives the plant constants, limits and PDOB gains.
The per-period computation is :class:`services.control.EMPSCController`'s (PDOB update, σ (40),
tree look-up, (38)); this module only adds what a node needs on top of it:

- σ outside the law's box is projected onto the box (the nearest feasible parameter, hence the
  nearest feasible law) and flagged, instead of raising as the offline controller does;
- a measurement that is NaN, inf or out of range is rejected before it reaches the observer.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from services.bus import Measurement
from services.control import EMPSCController, PaperAParameters
from services.control.base import SpeedSample
from services.control.empsc import SigmaOutOfRangeError, clip_to_box
from services.control.params import PAPER_A
from services.explicit import ExplicitLaw
from services.runtime._settings import CURRENT_LIMIT_FACTOR, SIGMA_X_INDEX, SPEED_LIMIT_FACTOR, THETA_LIMIT
from services.runtime.artefacts import label
from services.synthesis import LoadedArtefact

#: The artefact kind this runtime can run.
SUPPORTED_KIND = "pmsm-empsc"
#: Relative tolerance when checking runtime.json's derived constants (A, B) against its own J, F, K_t.
CONSISTENCY_RTOL = 1e-9


class UnsupportedArtefact(ValueError):
    """An artefact this runtime cannot run (wrong kind, inconsistent runtime.json)."""


class SaturatingEMPSC(EMPSCController):
    """EMPSC whose σ is projected onto the law's box rather than refused.

    Attributes
    ----------
    saturated: σ of the last period lay outside the box (the projection was applied).
    uncovered: the law had no region at the projected σ (a hole in the partition); the previous
        command was held.
    """

    def __init__(
        self,
        law: ExplicitLaw,
        params: PaperAParameters,
        harmonics: tuple[int, ...],
        current_weight: float | None = None,
    ) -> None:
        super().__init__(law, law.problem, params, harmonics, current_weight)
        self._sigma_min, self._sigma_max = law.problem.theta_min, law.problem.theta_max
        self.saturated = False
        self.uncovered = False
        self._held = 0.0

    def reset(self) -> None:
        super().reset()
        self.saturated = self.uncovered = False
        self._held = 0.0

    def _solve(self, sigma: np.ndarray) -> tuple[float, float]:
        # The box is axis-aligned, so clipping is the Euclidean projection; it keeps u_c1 ≤ u_c2.
        # σ is this period's own array (EMPSCController.update), so it is clipped in place.
        self.saturated = clip_to_box(sigma, self._sigma_min, self._sigma_max)
        try:
            u_c, i_q_ref = super()._solve(sigma)
        except SigmaOutOfRangeError:
            self.uncovered = True
            return 0.0, self._held
        self.uncovered = False
        self._held = i_q_ref
        return u_c, i_q_ref


@dataclass(frozen=True)
class MeasurementLimits:
    """Ranges outside which a measurement is a fault (see _settings)."""

    omega_max: float
    current_max: float
    theta_max: float = THETA_LIMIT

    def reject_reason(self, m: Measurement) -> str | None:
        """Why ``m`` must not reach the controller, or None when it is plausible."""
        # Every period passes this test: a plausible measurement is told by comparisons alone (NaN
        # fails each of them, ±inf the first), without building the names of the values.
        i_d, i_q = m.i_dq
        inf, current_max = math.inf, self.current_max
        if (
            abs(m.t) < inf
            and abs(m.omega_m) <= self.omega_max
            and abs(i_d) <= current_max
            and abs(i_q) <= current_max
            and abs(m.theta_e) <= self.theta_max
            and abs(m.omega_m) < inf
            and abs(i_d) < inf
            and abs(i_q) < inf
            and abs(m.theta_e) < inf
        ):
            return None
        values = {"t": m.t, "theta_e": m.theta_e, "omega_m": m.omega_m, "i_d": m.i_dq[0], "i_q": m.i_dq[1]}
        for name, value in values.items():
            if not math.isfinite(value):
                return f"{name} = {value} is not finite"
        if abs(m.omega_m) > self.omega_max:
            return f"omega_m = {m.omega_m:.6g} rad/s beyond ±{self.omega_max:.6g}"
        if max(abs(m.i_dq[0]), abs(m.i_dq[1])) > self.current_max:
            return f"i_dq = {m.i_dq} A beyond ±{self.current_max:.6g}"
        if abs(m.theta_e) > self.theta_max:
            return f"theta_e = {m.theta_e:.6g} rad beyond ±{self.theta_max:.6g}"
        return None


@dataclass(frozen=True)
class Answer:
    """The runtime's answer to one measurement (the content of a Command)."""

    i_q_ref: float
    saturated: bool = False
    safe: bool = False
    reason: str = ""


@dataclass
class RuntimeController:
    """One loaded version, ready to run: its label, the controller and the measurement limits."""

    label: str
    controller: SaturatingEMPSC
    limits: MeasurementLimits
    params: PaperAParameters

    def command(self, m: Measurement, omega_ref: float) -> float:
        """One period of the law: i_q_ref (A) for measurement ``m`` and the reference ω_ref (rad/s)."""
        sample = SpeedSample(m.t, m.theta_e, m.omega_m, m.i_dq[0], m.i_dq[1])
        return self.controller.update(sample, omega_ref)

    def answer(self, m: Measurement, omega_ref: float) -> Answer:
        """What the runtime sends for ``m``: the law's command, or a safe one if ``m`` is rejected.

        The one decision shared by the live node and replay, so both treat a measurement alike.
        """
        reason = self.limits.reject_reason(m)
        if reason is not None:
            return Answer(i_q_ref=0.0, safe=True, reason=reason)
        i_q_ref = self.command(m, omega_ref)
        c = self.controller
        if c.saturated:
            return Answer(
                i_q_ref,
                saturated=True,
                reason="σ outside the law's box, saturated to the nearest feasible law",
            )
        if c.uncovered:
            return Answer(i_q_ref, saturated=True, reason="no region of the law at σ, previous command held")
        return Answer(i_q_ref)

    def adopt_state(self, previous: RuntimeController) -> bool:
        """Take over the observer of ``previous`` (a bumpless swap); False when the PDOBs differ."""
        same = (previous.params.harmonics == self.params.harmonics and previous.params.T_s == self.params.T_s
                and previous.controller.pdob.current_weight == self.controller.pdob.current_weight)
        if same:
            self.controller.pdob = previous.controller.pdob
        return same


def _parameters(runtime: dict[str, Any]) -> PaperAParameters:
    """PaperAParameters holding runtime.json's values; the fields it does not carry are unused here."""
    plant, limits, observer = runtime["plant"], runtime["limits"], runtime["observer"]
    if observer.get("type") != "pdob":
        raise UnsupportedArtefact(f"observer type {observer.get('type')!r} is not supported (only 'pdob')")
    params = dataclasses.replace(
        PAPER_A,
        T_s=float(runtime["sample_time"]),
        J=float(plant["J"]),
        F=float(plant["F"]),
        K_t=float(plant["K_t"]),
        p=int(plant["p"]),
        i_q_max=float(limits["i_q_max"]),
        K_rho=float(observer["K_rho"]),
        kappa1=float(observer["kappa1"]),
        kappa2=float(observer["kappa2"]),
        harmonics=tuple(int(n) for n in observer["harmonics"]),
    )
    for name in ("a", "b", "A", "B"):
        if not math.isclose(getattr(params, name), float(plant[name]), rel_tol=CONSISTENCY_RTOL):
            raise UnsupportedArtefact(
                f"runtime.json is inconsistent: plant.{name} = {plant[name]} but J, F, K_t, T_s give "
                f"{getattr(params, name)}"
            )
    if not math.isclose(params.i_q_min, float(limits["i_q_min"]), rel_tol=CONSISTENCY_RTOL):
        raise UnsupportedArtefact(
            "runtime.json is inconsistent: limits are not symmetric (i_q_min ≠ −i_q_max)"
        )
    return params


def build_controller(loaded: LoadedArtefact) -> RuntimeController:
    """The controller of a verified artefact: law.json and runtime.json, nothing else."""
    runtime = json.loads(loaded.files["runtime.json"])
    if runtime.get("kind") != SUPPORTED_KIND:
        raise UnsupportedArtefact(
            f"artefact {label(loaded)} is of kind {runtime.get('kind')!r}; "
            f"this runtime runs {SUPPORTED_KIND!r}"
        )
    params = _parameters(runtime)
    law = ExplicitLaw.from_dict(json.loads(loaded.files[runtime.get("law", "law.json")]))
    # artefacts built before (24') carry no weight: their PDOB takes the default of params' current loop
    weight = runtime["observer"].get("carried_current_weight")
    controller = SaturatingEMPSC(law, params, params.harmonics, None if weight is None else float(weight))
    # The law builds its point evaluator on first use (most of a second for the paper's law), and the
    # observer's compiled update loads on its first call: one period at standstill does both now,
    # before the node declares itself ready, not in the first control period (or during a swap).
    controller.update(SpeedSample(0.0, 0.0, 0.0, 0.0, 0.0), 0.0)
    controller.reset()
    limits = MeasurementLimits(
        omega_max=SPEED_LIMIT_FACTOR * float(law.problem.theta_max[SIGMA_X_INDEX]),
        current_max=CURRENT_LIMIT_FACTOR * params.i_q_max,
    )
    return RuntimeController(label=label(loaded), controller=controller, limits=limits, params=params)
