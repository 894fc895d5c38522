"""Property tests of the exact mp-QP solver against an independent online oracle (piqp).

Random strictly convex mp-QPs (nz ≤ 4, nθ ≤ 3, m ≤ 10), built so that some parameter is feasible
(z = 0 is strictly feasible at the centre of the box), and made degenerate on purpose:

* ``duplicate``: an exact copy of a row;
* ``multiple``: a positive multiple of a row (the same half-space, a different scale);
* ``sum``: the sum of two rows, implied by them and active whenever both are (LICQ fails on a
  full-dimensional set of θ);
* ``vertex``: nz + 1 rows through the unconstrained optimum at one θ₀ (primal degeneracy and
  weakly active rows there), or through an arbitrary point (``vertex_any``);
* ``parameter``: a row with A_i = 0, a pure constraint on θ, so the feasible set is not the box;
* an optional A_theta cut of the parameter box.

The properties (issue 2 §4): the law equals piqp to 1e-6 relative; infeasibility agrees both ways
(off a 1e-6 band around the feasible set's boundary); sampled points lie strictly inside at most one
region and every feasible one in at least one; ``outputs=[0]`` gives the first output and merges
laws. Bad input raises ``InvalidProblemError`` up front.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from services.explicit import MPQP, InvalidProblemError, solve
from tests.explicit.oracle import PiqpOracle, feasibility_margin, kkt_residual, relative_error, solve_qp

#: The relative agreement the issue asks for.
REL_TOL = 1e-6
#: Points nearer than this (LP margin, ~z units) to the feasible set's boundary are not judged on feasibility.
BOUNDARY_BAND = 1e-6
#: A point is strictly inside a region when every row has at least this slack (scaled θ units).
STRICT = 1e-7
#: A point is in a region "within tolerance" when no row is violated by more than this (scaled θ units).
INSIDE_TOL = 1e-6

PROPERTY_SETTINGS = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

ORACLE = PiqpOracle()
KINDS = ("duplicate", "multiple", "sum", "vertex", "vertex_any", "parameter")


def _vertex_rows(rng, count, z0, s0, nth, nz):
    """``count`` rows a z ≤ b' + B's that all hold with equality at (z0, s0), with b' > 0."""
    rows = []
    norm2 = float(z0 @ z0)
    if norm2 < 1e-6:
        return rows
    for _ in range(count):
        b_i = rng.uniform(0.2, 1.0)
        B_i = rng.normal(size=nth) * 0.5
        r = rng.normal(size=nz)
        a_i = r + ((b_i + B_i @ s0 - r @ z0) / norm2) * z0
        rows.append((a_i, b_i, B_i))
    return rows


@st.composite
def mpqps(draw) -> tuple[MPQP, list[str]]:
    """A random strictly convex mp-QP and the list of degeneracies put into it."""
    nz = draw(st.integers(1, 4))
    nth = draw(st.integers(1, 3))
    m_base = draw(st.integers(1, 6))
    kinds = draw(st.lists(st.sampled_from(KINDS), max_size=3))
    cut = draw(st.booleans())
    unit = draw(st.sampled_from([1.0, 0.05, 20.0]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))

    M = rng.normal(size=(nz, nz))
    H = M @ M.T + 0.2 * np.eye(nz)
    # Everything is drawn in the scaled parameter s ∈ [-1, 1]^nθ and mapped to θ = c + d∘s below.
    f_s = rng.normal(size=nz) * 0.5
    F_s = rng.normal(size=(nz, nth)) * 1.5
    A = [rng.normal(size=nz) for _ in range(m_base)]
    b_s = [rng.uniform(0.1, 1.0) for _ in range(m_base)]
    B_s = [rng.normal(size=nth) * 0.7 for _ in range(m_base)]
    for kind in kinds:
        j, k = rng.integers(len(A)), rng.integers(len(A))
        if kind == "duplicate":
            A.append(A[j].copy()), b_s.append(b_s[j]), B_s.append(B_s[j].copy())
        elif kind == "multiple":
            alpha = float(rng.choice([0.5, 2.0, 3.0]))
            A.append(alpha * A[j]), b_s.append(alpha * b_s[j]), B_s.append(alpha * B_s[j])
        elif kind == "sum":
            A.append(A[j] + A[k]), b_s.append(b_s[j] + b_s[k]), B_s.append(B_s[j] + B_s[k])
        elif kind in ("vertex", "vertex_any"):
            s0 = rng.uniform(-0.7, 0.7, size=nth)
            z0 = (-np.linalg.solve(H, f_s + F_s @ s0) if kind == "vertex"
                  else rng.normal(size=nz))
            for a_i, b_i, B_i in _vertex_rows(rng, nz + 1, z0, s0, nth, nz):
                A.append(a_i), b_s.append(b_i), B_s.append(B_i)
        elif kind == "parameter":
            A.append(np.zeros(nz)), b_s.append(rng.uniform(0.2, 0.8)), B_s.append(rng.normal(size=nth))
    A, b_s, B_s = np.array(A[:10]), np.array(b_s[:10]), np.array(B_s[:10])

    c = rng.normal(size=nth) * unit
    d = unit * rng.uniform(0.5, 2.0, size=nth)
    F = F_s / d
    B = B_s / d
    A_theta = b_theta = None
    if cut:
        r = rng.normal(size=nth)
        A_theta = (r / d).reshape(1, nth)
        b_theta = np.array([rng.uniform(0.3, 0.9) * np.linalg.norm(r) + (r / d) @ c])
    problem = MPQP(H=H, f=f_s - F @ c, F=F, A=A, b=b_s - B @ c, B=B,
                   theta_min=c - d, theta_max=c + d, A_theta=A_theta, b_theta=b_theta)
    return problem, list(kinds) + (["cut"] if cut else [])


def _describe(problem: MPQP) -> str:
    """The problem's data, printed so that a failing example can be rebuilt outside hypothesis."""
    with np.printoptions(precision=17, floatmode="unique", threshold=10_000, linewidth=200):
        names = ["H", "f", "F", "A", "b", "B", "theta_min", "theta_max"]
        if problem.A_theta.shape[0]:
            names += ["A_theta", "b_theta"]
        return "MPQP(" + ", ".join(f"{n}=np.array({np.asarray(getattr(problem, n)).tolist()!r})"
                                   for n in names) + ")"


def _points(problem: MPQP, rng: np.random.Generator, count: int, spread: float = 1.0) -> np.ndarray:
    c = 0.5 * (problem.theta_max + problem.theta_min)
    d = 0.5 * (problem.theta_max - problem.theta_min)
    return c + d * rng.uniform(-spread, spread, size=(count, problem.ntheta))


def _scaled_slack(region, theta: np.ndarray, d: np.ndarray) -> float:
    """max_i (A_r θ − b_r)_i / ‖A_r,i ∘ d‖: the worst row, in scaled θ units (< 0 strictly inside)."""
    norms = np.linalg.norm(region.A_r * d, axis=1)
    return float(np.max((region.A_r @ theta - region.b_r) / norms))


def _scaled_slack_many(region, thetas: np.ndarray, d: np.ndarray) -> np.ndarray:
    """:func:`_scaled_slack` at each row of ``thetas``."""
    norms = np.linalg.norm(region.A_r * d, axis=1)
    return np.max((thetas @ region.A_r.T - region.b_r) / norms, axis=1)


@given(mpqps())
@PROPERTY_SETTINGS
def test_law_equals_piqp_at_random_parameters(case):
    problem, kinds = case
    law = solve(problem)
    rng = np.random.default_rng(1)
    centres = np.array([r.center for r in law.regions]).reshape(-1, problem.ntheta)
    thetas = np.vstack([_points(problem, rng, 40), centres[:20]])
    compared = 0
    for theta in thetas:
        reference = solve_qp(problem, theta, ORACLE)
        value = law(theta)
        if reference is None or value is None:
            continue
        compared += 1
        err = relative_error(value, reference)
        if err > REL_TOL:
            kkt_law, kkt_ref = kkt_residual(problem, theta, value), kkt_residual(problem, theta, reference)
            pytest.fail(f"{kinds}: law {value} vs piqp {reference} at θ={theta} (error {err:.2e}; KKT "
                        f"residual law {kkt_law:.1e}, piqp {kkt_ref:.1e})\n{_describe(problem)}")
    # The centre of every region is feasible, so at least the centres were compared.
    assert compared >= min(len(centres), 20)
    # Each region's value function, at its centre, is the optimal value of piqp's solution there.
    for region in law.regions[:20]:
        reference = solve_qp(problem, region.center, ORACLE)
        theta = region.center
        value = 0.5 * theta @ region.Q_v @ theta + region.q_v @ theta + region.c_v
        expected = problem.objective(reference, theta)
        scale = max(1.0, abs(expected))
        assert abs(value - expected) <= REL_TOL * scale, (
            f"{kinds}: value function {value} vs piqp's objective {expected} at θ={theta}\n"
            f"{_describe(problem)}")


@given(mpqps())
@PROPERTY_SETTINGS
def test_infeasible_parameters_agree_with_piqp(case):
    problem, kinds = case
    law = solve(problem)
    rng = np.random.default_rng(2)
    # Inside the box, and up to 30 % beyond it (where every θ is outside the parameter set).
    thetas = np.vstack([_points(problem, rng, 40), _points(problem, rng, 10, spread=1.3)])
    batch = law.evaluate(thetas)
    assert batch.shape == (len(thetas), problem.nz)
    d = 0.5 * (problem.theta_max - problem.theta_min)
    c = 0.5 * (problem.theta_max + problem.theta_min)
    for theta, row in zip(thetas, batch, strict=True):
        value = law(theta)
        assert (value is None) == bool(np.all(np.isnan(row))), f"law(θ) and evaluate disagree at {theta}"
        assert value is None or not np.any(np.isnan(row))
        reference = solve_qp(problem, theta, ORACLE)
        if (reference is None) == (value is None):
            continue
        # Disagreement is allowed only on the boundary band of the feasible set or of the box.
        s = (theta - c) / d
        near_box = abs(np.max(np.abs(s)) - 1.0) <= BOUNDARY_BAND
        if problem.A_theta.shape[0]:
            cut = (problem.A_theta @ theta - problem.b_theta) / np.linalg.norm(problem.A_theta * d, axis=1)
            near_box |= bool(np.any(np.abs(cut) <= BOUNDARY_BAND))
        inside_box = np.max(np.abs(s)) <= 1.0
        margin = feasibility_margin(problem, theta) if inside_box else -np.inf
        assert near_box or abs(margin) <= BOUNDARY_BAND, (
            f"{kinds}: law says {'feasible' if value is not None else 'infeasible'}, piqp says "
            f"{'feasible' if reference is not None else 'infeasible'} at θ={theta.tolist()} "
            f"(LP margin {margin:.2e})\n{_describe(problem)}")


def _pairwise_overlap(regions, d: np.ndarray) -> tuple[int, int, float] | None:
    """The first pair of regions whose intersection holds a ball of radius > STRICT (scaled units)."""
    for i in range(len(regions)):
        for j in range(i + 1, len(regions)):
            A = np.vstack([regions[i].A_r, regions[j].A_r]) * d  # rows in s = (θ − c)/d, up to b
            b = np.concatenate([regions[i].b_r, regions[j].b_r])
            norms = np.linalg.norm(A, axis=1)
            n = A.shape[1]
            # θ = c + d s: A_r θ ≤ b_r  ⇔  (A_r d) s ≤ b_r − A_r c; solve in θ directly with ball in s.
            res = linprog(np.r_[np.zeros(n), -1.0],
                          A_ub=np.hstack([np.vstack([regions[i].A_r, regions[j].A_r]), norms[:, None]]),
                          b_ub=b, bounds=[(None, None)] * n + [(None, 1.0)], method="highs")
            if res.status == 0 and res.x[-1] > 10 * STRICT:
                return i, j, float(res.x[-1])
    return None


@given(mpqps())
@PROPERTY_SETTINGS
def test_points_fall_in_exactly_one_region(case):
    problem, kinds = case
    law = solve(problem)
    assert law.n_regions == len(law.regions) >= 1
    d = 0.5 * (problem.theta_max - problem.theta_min)
    for region in law.regions:
        assert region.radius > 0, f"{kinds}: a region of the partition is not full-dimensional"
        assert _scaled_slack(region, region.center, d) < 0, "a region's centre is not inside it"
    rng = np.random.default_rng(3)
    thetas = _points(problem, rng, 150)
    slack = np.column_stack([_scaled_slack_many(r, thetas, d) for r in law.regions])
    strictly_inside = np.sum(slack < -STRICT, axis=1)
    worst = int(np.argmax(strictly_inside))
    sets = [law.regions[i].active_set for i in np.flatnonzero(slack[worst] < -STRICT)]
    assert strictly_inside[worst] <= 1, (
        f"{kinds}: θ={thetas[worst].tolist()} lies strictly inside regions with active sets {sets}\n"
        f"{_describe(problem)}")
    for theta, row in zip(thetas, slack, strict=True):
        if row.min() > INSIDE_TOL and solve_qp(problem, theta, ORACLE) is not None:
            margin = feasibility_margin(problem, theta)
            assert margin <= BOUNDARY_BAND, f"{kinds}: feasible θ={theta} (margin {margin:.2e}) in no region"
    if law.n_regions <= 12:
        overlap = _pairwise_overlap(law.regions, d)
        assert overlap is None, f"{kinds}: regions {overlap[:2]} overlap (ball of radius {overlap[2]:.2e})"


@given(mpqps())
@settings(PROPERTY_SETTINGS, max_examples=25)
def test_first_output_restriction(case):
    problem, kinds = case
    full = solve(problem)
    first = solve(problem, outputs=[0])
    assert first.n_regions == full.n_regions
    assert 1 <= first.n_laws <= first.n_regions
    assert full.n_laws <= full.n_regions
    rng = np.random.default_rng(4)
    thetas = np.vstack([_points(problem, rng, 30),
                        np.array([r.center for r in full.regions]).reshape(-1, problem.ntheta)[:20]])
    batch = first.evaluate(thetas)
    assert batch.shape == (len(thetas), 1)
    for theta, row in zip(thetas, batch, strict=True):
        u, z = first(theta), full(theta)
        if z is None:
            assert u is None or abs(feasibility_margin(problem, theta)) <= BOUNDARY_BAND
            continue
        assert u is not None and u.shape == (1,)
        assert abs(u[0] - z[0]) <= REL_TOL * max(1.0, abs(z[0])), f"{kinds}: u {u} vs z₀ {z[0]} at {theta}"
        assert abs(row[0] - u[0]) <= REL_TOL * max(1.0, abs(u[0]))


def test_first_output_merges_laws_of_a_horizon():
    """A 2-step horizon with input bounds: z₁ saturates independently of z₀ in part of the space,
    so distinct optimisers share the first output and ``n_laws`` < ``n_regions``."""
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    problem = MPQP(H=H, f=np.zeros(2), F=np.array([[1.0, 0.0], [0.0, 1.0]]),
                   A=np.vstack([np.eye(2), -np.eye(2)]), b=np.ones(4), B=np.zeros((4, 2)),
                   theta_min=-4 * np.ones(2), theta_max=4 * np.ones(2))
    full = solve(problem)
    first = solve(problem, outputs=[0])
    assert first.n_regions == full.n_regions == 9  # each of z₀, z₁ ∈ {lower, free, upper}
    assert first.n_laws < first.n_regions
    for theta in np.random.default_rng(5).uniform(-4, 4, size=(200, 2)):
        reference = solve_qp(problem, theta, ORACLE)
        assert abs(first(theta)[0] - reference[0]) <= REL_TOL * max(1.0, abs(reference[0]))


# -- bad input -------------------------------------------------------------------------------------

def _good(**override):
    data = dict(H=np.eye(2), f=np.zeros(2), F=np.ones((2, 1)), A=np.eye(2), b=np.ones(2),
                B=np.zeros((2, 1)), theta_min=[-1.0], theta_max=[1.0])
    data.update(override)
    return data


@pytest.mark.parametrize("override, message", [
    (dict(H=np.array([[1.0, 0.0], [0.0, -1.0]])), "positive definite"),
    (dict(H=np.array([[1.0, 1.0], [1.0, 1.0]])), "positive definite"),
    (dict(H=np.zeros((2, 2))), "positive definite"),
    (dict(H=np.array([[1.0, 2.0], [0.0, 1.0]])), "symmetric"),
    (dict(H=np.eye(3)), "f"),
    (dict(f=np.zeros(3)), "f"),
    (dict(F=np.ones((2, 2))), "F"),
    (dict(A=np.eye(3)), "A must have shape"),
    (dict(b=np.ones(3)), "b"),
    (dict(B=np.zeros((3, 1))), "B"),
    (dict(B=np.zeros((2, 2))), "B"),
    (dict(theta_max=[1.0, 2.0]), "theta_max"),
    (dict(theta_max=[-2.0]), "theta_max"),
    (dict(A_theta=np.ones((1, 1))), "A_theta"),
    (dict(A_theta=np.ones((1, 2)), b_theta=[1.0]), "A_theta"),
    (dict(f=np.array([np.nan, 0.0])), "non-finite"),
])
def test_bad_input_is_refused_up_front(override, message):
    with pytest.raises(InvalidProblemError, match=message):
        MPQP(**_good(**override))


@given(st.integers(1, 4), st.integers(0, 2**32 - 1), st.floats(-1.0, 0.0))
@settings(max_examples=30, deadline=None, derandomize=True)
def test_not_positive_definite_is_refused(nz, seed, smallest):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(nz, nz)))
    eig = rng.uniform(0.5, 3.0, size=nz)
    eig[0] = smallest  # ≤ 0: indefinite or singular
    H = Q @ np.diag(eig) @ Q.T
    with pytest.raises(InvalidProblemError, match="positive definite"):
        MPQP(H=H, f=np.zeros(nz), F=np.zeros((nz, 1)), A=np.eye(nz), b=np.ones(nz),
             B=np.zeros((nz, 1)), theta_min=[0.0], theta_max=[1.0])


def test_bad_outputs_are_refused():
    problem = MPQP(**_good())
    for outputs in ([2], [-1], []):
        with pytest.raises(InvalidProblemError):
            solve(problem, outputs=outputs)
