"""Every tolerance and default of services.control, in one place.

Paper A's own parameters (Tables 2 and 3) are in :mod:`.params`; these are the choices this
package makes around them.
"""

from __future__ import annotations

# --- metrics -------------------------------------------------------------------------------------
#: Highest harmonic order counted by the THD.
THD_MAX_ORDER = 40
#: Settling band, as a fraction of the step size.
SETTLING_BAND = 0.02
#: A load-step response has recovered once its deviation is back below this fraction of the dip.
RECOVERY_FRACTION = 0.1
#: The THD window may shrink to this fraction of the whole-period span of the record when a shorter
#: span holds a whole number of periods more exactly on the sample grid.
THD_MIN_SPAN_FRACTION = 0.5
#: Samples by which two candidate THD spans may differ in their distance to the sample grid and
#: still count as equally whole (round-off of K/(f_e Δt)).
PERIOD_GRID_TOL = 1e-9
#: Relative tolerance on a uniform sample period.
UNIFORM_SAMPLING_RTOL = 1e-6

# --- the EMPSC parameter box (see services.control.empsc) ----------------------------------------
#: Speed range of x_d and x as a multiple of the rated speed.
SPEED_MARGIN = 1.2
#: ε range as a multiple of T_s K_t i_q_max / J.
EPSILON_MARGIN = 2.0
#: d_x range as a multiple of the ε range.
D_X_MARGIN = 4.0

# --- MPC-ESO ----------------------------------------------------------------------------------------
#: ESO bandwidth ω_o / 2π (Hz); the choice is argued in services.control.eso.
ESO_BANDWIDTH_HZ = 50.0

# --- the online QP oracle ------------------------------------------------------------------------
#: piqp's absolute and relative tolerances on the residuals and on the duality gap: the oracle must
#: agree with the explicit law to 1e-6, and an interior point's distance to a weakly active
#: constraint shrinks only like the square root of the gap.
ONLINE_QP_EPS = 1e-12
#: piqp's iteration limit per QP.
ONLINE_QP_MAX_ITER = 200
#: Slacks below which the polish treats a constraint as active, tried in turn until one active set
#: gives a KKT point: piqp can stop with an active row at up to ~3e-5 of slack where the cost is flat
#: along it (u_c, weighted by 2B² ≈ 0.016). Trying more sets is safe: a strictly convex QP has one KKT
#: point, and every candidate is checked against the KKT conditions before it is returned.
POLISH_ACTIVE_SLACKS = (1e-6, 1e-5, 1e-4, 1e-3)
#: Violation of primal feasibility or of multiplier signs the polished solution may show.
POLISH_KKT_TOL = 1e-10
