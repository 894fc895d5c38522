"""Loader of the MPQP1 benchmark set (100 mp-QPs) into :class:`services.explicit.MPQP` objects.

The file lives in the shared folder beside the repository, ``<repo>/../shared/benchmarks/mpqp1/mpqp1.mat``.
Field mapping (shared/benchmarks/mpqp1/README.md), record i of ``loadmat(path)["problem"][0]``:

    Q -> H,  c -> f,  Ht -> F,  A -> A,  b -> b,  F -> B,  Tmin/Tmax -> theta_min/theta_max

so that the problem is  min ½ zᵀHz + (f + Fθ)ᵀz  s.t.  A z ≤ b + Bθ,  theta_min ≤ θ ≤ theta_max.
``CRA, CRb`` are the same box as inequalities and are checked, not used.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import numpy as np

from services.explicit.problem import MPQP

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
MPQP1_PATH = REPO_ROOT.parent / "shared" / "benchmarks" / "mpqp1" / "mpqp1.mat"


@dataclass(frozen=True)
class BenchmarkProblem:
    """One MPQP1 record: its 1-based index in the set and the problem."""

    index: int
    problem: MPQP

    @property
    def name(self) -> str:
        return f"mpqp1-{self.index:03d}"


def _record_to_mpqp(record: np.void) -> MPQP:
    def field(name: str) -> np.ndarray:
        return np.asarray(record[name], dtype=float)

    H = field("Q")
    nz = H.shape[0]
    A = field("A").reshape(-1, nz)
    m = A.shape[0]
    theta_min = field("Tmin").reshape(-1)
    ntheta = theta_min.size
    problem = MPQP(
        H=H,
        f=field("c").reshape(nz),
        F=field("Ht").reshape(nz, ntheta),
        A=A,
        b=field("b").reshape(m),
        B=field("F").reshape(m, ntheta),
        theta_min=theta_min,
        theta_max=field("Tmax").reshape(ntheta),
    )
    cra, crb = field("CRA").reshape(-1, ntheta), field("CRb").reshape(-1)
    box_a = np.vstack([np.eye(ntheta), -np.eye(ntheta)])
    box_b = np.concatenate([problem.theta_max, -problem.theta_min])
    # Every row of CRA θ ≤ CRb must be one of the box rows; otherwise the README's mapping is wrong.
    for row, rhs in zip(cra, crb, strict=True):
        hit = np.all(np.isclose(box_a, row), axis=1) & np.isclose(box_b, rhs)
        if not hit.any():
            raise ValueError(f"MPQP1 record has a CRA row {row} ≤ {rhs} that is not a box row")
    return problem


def load_mpqp1(path: pathlib.Path | str = MPQP1_PATH) -> list[BenchmarkProblem]:
    """All 100 problems of the set, in file order, indexed from 1."""
    import scipy.io

    path = pathlib.Path(path)
    if not path.exists():
        raise FileNotFoundError(f"MPQP1 set not found at {path}; it ships in shared/benchmarks/mpqp1")
    records = scipy.io.loadmat(str(path))["problem"][0]
    return [BenchmarkProblem(i + 1, _record_to_mpqp(r)) for i, r in enumerate(records)]
