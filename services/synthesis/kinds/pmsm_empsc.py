"""Kind ``pmsm-empsc``: paper A's explicit MPC speed controller with the PDOB, from physical parameters.

The spec holds the drive (Table 2), the loop period, the PDOB gains and harmonics (Table 3), the
horizon and weights, and optionally the ranges of σ; each field defaults to the paper's value
(``services.control.params.PAPER_A``).  The mp-QP comes from ``services.control.empsc`` — this
module only maps fields and describes, for a runtime, how σ is assembled each period.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from services.control.empsc import APPLIED_OUTPUTS, SIGMA_NAMES, SigmaBox, build_empsc_problem
from services.control.params import PAPER_A, PaperAParameters
from services.control.pdob import drive_current_weight

from . import BuiltController, Kind, SpecBase

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Order = Annotated[int, Field(ge=1, le=100)]


class SigmaRanges(BaseModel):
    """Half-widths of the box of σ = [d_x, x_d, x, ε, u_c1, u_c2]; omitted ones follow SigmaBox.for_drive."""

    model_config = ConfigDict(extra="forbid")

    d_x: Positive | None = Field(None, description="|d_x| bound (rad/s).")
    omega: Positive | None = Field(None, description="|x_d|, |x| bound (rad/s).")
    epsilon: Positive | None = Field(None, description="|ε| bound (rad/s).")
    u_c: Positive | None = Field(None, description="|u_c1|, |u_c2| bound (A).")


class PmsmEmpscSpec(SpecBase):
    """Paper A's EMPSC + PDOB; SI units (rad/s, A, Nm, s).

    Defaults are ``services.control.params.PAPER_A``: Tables 2 and 3, with the deviations documented there.
    """

    J: Positive = Field(PAPER_A.J, description="Inertia (kg·m²).")
    F: NonNegative = Field(PAPER_A.F, description="Viscous friction (Nm·s/rad).")
    K_t: Positive = Field(PAPER_A.K_t, description="Torque constant (Nm/A).")
    p: Annotated[int, Field(ge=1, le=64)] = Field(PAPER_A.p, description="Pole pairs.")
    R_s: Positive = Field(PAPER_A.R_s, description="Stator resistance (Ω).")
    L_d: Positive = Field(PAPER_A.L_d, description="d-axis inductance (H).")
    L_q: Positive = Field(PAPER_A.L_q, description="q-axis inductance (H).")
    V_dc: Positive = Field(PAPER_A.V_dc, description="DC bus (V).")
    n_rated_rpm: Positive = Field(PAPER_A.n_rated_rpm, description="Rated speed (rpm).")
    i_q_max: Positive = Field(PAPER_A.i_q_max, description="Current limit: |i_q_ref| ≤ i_q_max (A).")
    T_s: Annotated[float, Field(gt=0, le=1.0)] = Field(PAPER_A.T_s, description="Speed-loop period (s).")
    K_rho: Positive = Field(PAPER_A.K_rho, description="PDOB adaptation gain K_ρ.")
    kappa1: Positive = Field(PAPER_A.kappa1, description="Lower PDOB margin κ1.")
    kappa2: Positive = Field(PAPER_A.kappa2, description="Upper PDOB margin κ2.")
    harmonics: Annotated[list[Order], Field(max_length=12)] = Field(
        default_factory=lambda: list(PAPER_A.harmonics), description="Electrical orders the PDOB estimates."
    )
    N_p: Annotated[int, Field(ge=1, le=30)] = Field(PAPER_A.N_p, description="Prediction horizon.")
    q_weight: Positive = Field(PAPER_A.q_weight, description="Q = q_weight·I.")
    r_weight: Positive = Field(PAPER_A.r_weight, description="R = r_weight·I.")
    sigma_ranges: SigmaRanges = Field(default_factory=SigmaRanges, description="Box of σ (optional).")


def _parameters(spec: PmsmEmpscSpec) -> PaperAParameters:
    fields = {f.name for f in dataclasses.fields(PaperAParameters)}
    given = {key: value for key, value in spec.model_dump().items() if key in fields}
    given["harmonics"] = tuple(spec.harmonics)
    if spec.kappa1 > spec.kappa2:
        raise ValueError(f"kappa1 = {spec.kappa1:g} must not exceed kappa2 = {spec.kappa2:g}")
    return dataclasses.replace(PAPER_A, **given)


def build(spec: PmsmEmpscSpec) -> BuiltController:
    params = _parameters(spec)
    default_box = SigmaBox.for_drive(params)
    box = dataclasses.replace(default_box, **{k: v for k, v in spec.sigma_ranges.model_dump().items()
                                              if v is not None})
    problem = build_empsc_problem(params, box=box)
    return BuiltController(
        problem=problem,
        outputs=tuple(APPLIED_OUTPUTS),
        parameter_names=tuple(SIGMA_NAMES),
        output_names=("u_c", "U_0"),
        runtime={
            "sample_time": params.T_s,
            "plant": {"J": params.J, "F": params.F, "K_t": params.K_t, "p": params.p,
                      "a": params.a, "b": params.b, "A": params.A, "B": params.B},
            "limits": {"i_q_min": params.i_q_min, "i_q_max": params.i_q_max},
            "observer": {
                "type": "pdob",
                "reference": "services/control/pdob.py (paper A Section III, a·x form, ū = u + u_c)",
                "K_rho": params.K_rho, "kappa1": params.kappa1, "kappa2": params.kappa2,
                "harmonics": list(params.harmonics),
                "regressor": "φ = [1, sin nθ_e, cos nθ_e for n in harmonics]",
                "current_input": "ī(k) = (1 − w) i_q(k+1) + w i_q(k), the measured q current carried "
                "over period k (24')",
                "carried_current_weight": drive_current_weight(params),
            },
            "sigma": {
                "names": list(SIGMA_NAMES),
                "assembly": {
                    "d_x": "ε(k) − (x(k) − A x(k−1) − B ī(k−1)), 0 at k = 0 (34), (24')",
                    "x_d": "speed reference ω_ref (rad/s)",
                    "x": "measured speed ω_m(k) (rad/s)",
                    "epsilon": "T_s φ(k)ᵀρ̂_J(k) (27)",
                    "u_c1": "b⁻¹ min(κ1 e_x, κ2 e_x), e_x = x(k) − x̂(k) (22')",
                    "u_c2": "b⁻¹ max(κ1 e_x, κ2 e_x) (22')",
                },
                "out_of_range": "refuse: σ outside parameters.theta_min/theta_max is an error; "
                "never extrapolate",
            },
            "applied": {"i_q_ref": "U_0 − u_c, paper A (38), then clamp to [i_q_min, i_q_max]",
                        "observer_input": "PDOB.apply(u = i_q_ref, u_c = u_c)"},
        },
    )


KIND = Kind(name="pmsm-empsc", spec_model=PmsmEmpscSpec, build=build,
            summary="Paper A: explicit MPC speed control of a PMSM with the PDOB (physical parameters).")
