"""The exploration's compiled dual active-set QP (services.explicit.dual_qp) against the independent
piqp oracle, on the degenerate random mp-QPs of the property tests and on MPQP1 problems.

What it claims, and what is checked:
* OPTIMAL: z is the optimiser (equal to the oracle's to 1e-6 relative, KKT residual tiny);
* INFEASIBLE: the oracle finds no z either, and the certificate w ≥ 0 has wᵀA ≈ 0 and wᵀh < 0;
* a strictly complementary active set is the one ``ActiveSetAlgebra.identify`` reads off z.
UNSETTLED is allowed (the caller falls back to piqp), but must stay rare on these problems.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given

from services.explicit.active_set import ActiveSetAlgebra
from services.explicit.dual_qp import INFEASIBLE, OPTIMAL, UNSETTLED, DualActiveSetQP
from services.explicit.online import FeasibilityTest
from tests.benchmarks.mpqp1 import MPQP1_PATH, load_mpqp1
from tests.explicit.oracle import feasibility_margin, kkt_residual, relative_error, solve_qp
from tests.explicit.test_properties import BOUNDARY_BAND, PROPERTY_SETTINGS, REL_TOL, mpqps

#: Points per random problem, and per MPQP1 problem.
POINTS = 30
MPQP1_POINTS = 60
#: MPQP1 problems with badly scaled rows (1e7 right-hand sides), near-dependent rows and nz up to 8.
MPQP1_PROBLEMS = (2, 7, 11, 24, 31, 51)
#: Largest share of UNSETTLED answers accepted on MPQP1 (measured: at most 3 of 100 per problem).
MAX_UNSETTLED_SHARE = 0.1


def _check(problem, qp: DualActiveSetQP, algebra: ActiveSetAlgebra, theta: np.ndarray) -> int:
    result = qp(theta)
    if result.status == UNSETTLED:
        return UNSETTLED
    reference = solve_qp(problem, theta)
    margin = feasibility_margin(problem, theta)
    if result.status == OPTIMAL:
        assert reference is not None or margin > -BOUNDARY_BAND, f"optimal, the oracle infeasible at {theta}"
        assert kkt_residual(problem, theta, result.z) < 1e-8
        if reference is not None:
            assert relative_error(result.z, reference) < REL_TOL or \
                problem.objective(result.z, theta) <= problem.objective(reference, theta) + 1e-12
        if result.active is not None:
            assert result.active == algebra.identify(result.z, theta)
    else:
        assert result.status == INFEASIBLE
        assert reference is None or margin < BOUNDARY_BAND, f"infeasible where the oracle solved at {theta}"
        w = result.certificate
        assert np.all(w >= 0) and w.any()
        h = problem.b + problem.B @ theta
        assert w @ h < 0
        assert np.abs(w @ problem.A).max() <= 1e-6 * np.abs(w) @ np.abs(problem.A).max(axis=1)
    return result.status


@PROPERTY_SETTINGS
@given(mpqps())
def test_dual_qp_agrees_with_the_oracle_on_degenerate_problems(case) -> None:
    problem, _ = case
    scaled, _, _ = problem.scaled()
    qp, algebra = DualActiveSetQP(scaled), ActiveSetAlgebra(scaled)
    rng = np.random.default_rng(0)
    statuses = [_check(scaled, qp, algebra, s) for s in rng.uniform(-1.2, 1.2, (POINTS, scaled.ntheta))]
    assert statuses.count(UNSETTLED) <= POINTS // 10


@pytest.mark.skipif(not MPQP1_PATH.exists(), reason="MPQP1 benchmark data not present")
@pytest.mark.parametrize("index", MPQP1_PROBLEMS)
def test_dual_qp_agrees_with_the_oracle_on_mpqp1(index: int) -> None:
    scaled, _, _ = load_mpqp1()[index - 1].problem.scaled()
    qp, algebra = DualActiveSetQP(scaled), ActiveSetAlgebra(scaled)
    rng = np.random.default_rng(index)
    statuses = [_check(scaled, qp, algebra, s) for s in rng.uniform(-1, 1, (MPQP1_POINTS, scaled.ntheta))]
    assert statuses.count(UNSETTLED) <= MAX_UNSETTLED_SHARE * MPQP1_POINTS
    assert OPTIMAL in statuses or INFEASIBLE in statuses


#: A point of MPQP1 #24 (scaled θ, exact bits) where g_p of the entering row came out 0.0 exactly while
#: the row was no combination of the working set: the step length divided by zero (session 6, after
#: 371 725 regions of a 400 s exploration).
ZERO_SCHUR_THETA = ("0x1.a6cffeb8807f6p-6", "-0x1.fcdc7132a473bp-3", "-0x1.71dae67b7c92ap-2",
                    "0x1.fffce47c4fa42p-1", "0x1.5bb5b334ef2f6p-2", "0x1.4951c2225e70dp-1")


@pytest.mark.skipif(not MPQP1_PATH.exists(), reason="MPQP1 benchmark data not present")
def test_a_vanishing_step_denominator_takes_the_dual_step() -> None:
    scaled, _, _ = load_mpqp1()[23].problem.scaled()
    theta = np.array([float.fromhex(v) for v in ZERO_SCHUR_THETA])
    # _check holds the answer against the oracle; here the dual step that follows settles the QP
    assert _check(scaled, DualActiveSetQP(scaled), ActiveSetAlgebra(scaled), theta) == OPTIMAL


def test_certificate_proves_infeasibility_only_where_it_holds() -> None:
    """z ≤ θ and z ≥ 1: infeasible for θ < 1. The dual method's certificate proves it at θ = 0, and the
    same certificate proves nothing at θ = 2, where the QP is feasible."""
    from services.explicit import MPQP

    problem = MPQP(H=[[1.0]], f=[0.0], F=[[0.0]], A=[[1.0], [-1.0]], b=[0.0, -1.0], B=[[1.0], [0.0]],
                   theta_min=[-3.0], theta_max=[3.0])
    qp, test = DualActiveSetQP(problem), FeasibilityTest(problem)
    result = qp(np.array([0.0]))
    assert result.status == INFEASIBLE
    assert test.proves_infeasible(result.certificate, np.array([0.0]))
    assert not test.proves_infeasible(result.certificate, np.array([2.0]))
    feasible = qp(np.array([2.0]))
    assert feasible.status == OPTIMAL and feasible.z == pytest.approx([1.0]) and feasible.active == (1,)


#: Points of MPQP1 #51 (scaled θ, exact bits) where z from λ_W solved by G_WW missed rows of W by more
#: than DUAL_QP_FEASIBILITY allows (H spans many decades there), so the method left them to piqp; found
#: among the first 1004 point solves of its exploration, 136 of which were such.
ILL_CONDITIONED_THETAS = (
    ("0x0.0p+0",) * 7,
    ("-0x1.c42cb7b8a9e96p-6", "-0x1.9ecf341be9d02p-4", "0x1.8106960b2d56dp-4", "0x1.fbb7cbc87d4c5p-5",
     "0x1.3f8fe8bafe030p-3", "-0x1.a5f79b2851876p-2", "-0x1.25d53a27005bcp-2"),
    ("0x1.92ab41f5226a1p-5", "-0x1.11f50ada4cd1ap-5", "0x1.00321564eceedp-6", "-0x1.a0bc699ec5b74p-7",
     "-0x1.64c59feb43624p-4", "0x1.e5e10dcc7c99ap-9", "0x1.b0c92b3d2d183p-6"),
)


@pytest.mark.skipif(not MPQP1_PATH.exists(), reason="MPQP1 benchmark data not present")
@pytest.mark.parametrize("point", ILL_CONDITIONED_THETAS)
def test_the_kkt_system_in_plain_coordinates_settles_what_g_ww_misses(point: tuple[str, ...]) -> None:
    scaled, _, _ = load_mpqp1()[50].problem.scaled()
    theta = np.array([float.fromhex(v) for v in point])
    # _check holds z, and the active set when strict, against the oracle
    assert _check(scaled, DualActiveSetQP(scaled), ActiveSetAlgebra(scaled), theta) == OPTIMAL
