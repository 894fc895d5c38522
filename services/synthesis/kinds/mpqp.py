"""Kind ``mpqp``: a raw mp-QP, its fields as JSON arrays (services/explicit/problem.py)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_validator

from services.explicit.problem import MPQP

from .._settings import MAX_MATRIX_DIM
from . import BuiltController, Kind, SpecBase

# Finite numbers only: JSON has no NaN, but Python's parser accepts it, so refuse it here.
Number = Annotated[float, Field(allow_inf_nan=False)]
Vector = Annotated[list[Number], Field(max_length=MAX_MATRIX_DIM)]
Matrix = Annotated[list[Vector], Field(max_length=MAX_MATRIX_DIM)]
Label = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")]


class MpqpSpec(SpecBase):
    """min ½ zᵀHz + (f + Fθ)ᵀz  s.t.  Az ≤ b + Bθ,  theta_min ≤ θ ≤ theta_max,  A_theta θ ≤ b_theta."""

    H: Matrix = Field(description="Hessian, nz × nz, symmetric positive definite.")
    f: Vector = Field(description="Linear cost, length nz.")
    F: Matrix = Field(description="Parameter coupling of the cost, nz × nθ.")
    A: Matrix = Field(default_factory=list, description="Constraint matrix, m × nz.")
    b: Vector = Field(default_factory=list, description="Constraint offsets, length m.")
    B: Matrix = Field(default_factory=list, description="Parameter coupling of the constraints, m × nθ.")
    theta_min: Vector = Field(description="Lower bounds of θ, length nθ.")
    theta_max: Vector = Field(description="Upper bounds of θ, length nθ.")
    A_theta: Matrix | None = Field(None, description="Extra parameter constraints A_theta θ ≤ b_theta.")
    b_theta: Vector | None = None
    outputs: Annotated[list[Annotated[int, Field(ge=0)]], Field(max_length=MAX_MATRIX_DIM)] | None = Field(
        None, description="Indices of z the controller applies (default: all of z)."
    )
    parameter_names: list[Label] | None = Field(None, description="Names of the entries of θ.")

    @model_validator(mode="after")
    def _outputs_distinct(self) -> MpqpSpec:
        if self.outputs is not None and len(set(self.outputs)) != len(self.outputs):
            raise ValueError("outputs must not repeat an index")
        if self.outputs is not None and len(self.outputs) == 0:
            raise ValueError("outputs must name at least one index of z (or be omitted)")
        return self


def build(spec: MpqpSpec) -> BuiltController:
    """The spec's fields as an :class:`MPQP` (which validates shapes and H ≻ 0)."""
    problem = MPQP(
        H=spec.H,
        f=spec.f,
        F=spec.F,
        A=spec.A,
        b=spec.b,
        B=spec.B,
        theta_min=spec.theta_min,
        theta_max=spec.theta_max,
        A_theta=spec.A_theta,
        b_theta=spec.b_theta,
    )
    if spec.outputs is not None and max(spec.outputs) >= problem.nz:
        raise ValueError(f"outputs: index {max(spec.outputs)} is out of range for nz = {problem.nz}")
    if spec.parameter_names is not None and len(spec.parameter_names) != problem.ntheta:
        raise ValueError(
            f"parameter_names: {len(spec.parameter_names)} names given for nθ = {problem.ntheta} parameters"
        )
    outputs = tuple(spec.outputs) if spec.outputs is not None else None
    names = tuple(spec.parameter_names or (f"theta{i}" for i in range(problem.ntheta)))
    applied = outputs if outputs is not None else tuple(range(problem.nz))
    return BuiltController(
        problem=problem,
        outputs=outputs,
        parameter_names=names,
        output_names=tuple(f"z{i}" for i in applied),
        runtime={
            "theta": {"names": list(names), "assembly": "θ is supplied by the caller, in this order"},
            "outputs": {"names": [f"z{i}" for i in applied], "indices_of_z": list(applied)},
            "sample_time": None,
        },
    )


KIND = Kind(name="mpqp", spec_model=MpqpSpec, build=build, summary="A raw mp-QP (the fields of MPQP).")
