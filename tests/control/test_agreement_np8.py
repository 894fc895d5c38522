"""Issue 3's correctness criterion at paper A's horizon: on every period of a drive run the explicit
EMPSC law (N_p = 8) and the online QP give the same i_q_ref to 1e-6 A."""

from __future__ import annotations

import pytest

from services.control.empsc import APPLIED_OUTPUTS, applied_current, build_empsc_problem
from services.control.mpc import MPCESOController, OnlineMPCController
from services.control.simulation import run_scenario
from services.plants import PMSMDrive

AGREEMENT_TOL = 1e-6


@pytest.fixture(scope="module")
def law_np8():
    from services.explicit import solve

    return solve(build_empsc_problem(), outputs=APPLIED_OUTPUTS)


@pytest.mark.slow
@pytest.mark.parametrize("controller_class", [OnlineMPCController, MPCESOController])
def test_explicit_equals_online_on_every_period_of_a_drive_run(law_np8, controller_class):
    controller = controller_class()
    deviations = []
    solve_online = controller._solve

    def both(sigma):
        u_c, i_q_ref = solve_online(sigma)
        z = law_np8(sigma)
        assert z is not None, f"σ = {sigma} inside the box but outside the partition"
        deviations.append(abs(applied_current(z) - i_q_ref))
        return u_c, i_q_ref

    controller._solve = both
    run_scenario(controller, PMSMDrive(seed=1), 2000, 1.0, load_nm=0.05, load_from=0.6, load_to=0.8)
    assert len(deviations) == 2000
    assert max(deviations) < AGREEMENT_TOL
