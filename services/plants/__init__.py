"""Plant emulators. The PMSM drive of paper A: machine with torque ripple, inverter, sensors, current loop.

>>> from services.plants import PMSMDrive, RippleConfig
>>> drive = PMSMDrive(ripple=RippleConfig(), seed=1)
>>> sample, truth = drive.step(i_q_ref=1.0)      # one speed period T_s = 0.5 ms
"""

# _params comes first: _drive imports services.control, whose params module imports TAU_RATED from this
# package while it is still initialising.
from ._params import TABLE_2_F, TAU_RATED, DriveConfig, PMSMParams, RippleConfig  # noqa: I001
from ._current_loop import CurrentLoop, svpwm_limit
from ._drive import LoadProfile, PMSMDrive, TruthBatch
from ._machine import PMSMModel
from ._sensors import FOAW, CurrentSensors, Encoder

__all__ = [
    "TABLE_2_F",
    "TAU_RATED",
    "CurrentLoop",
    "CurrentSensors",
    "DriveConfig",
    "Encoder",
    "FOAW",
    "LoadProfile",
    "PMSMDrive",
    "PMSMModel",
    "PMSMParams",
    "RippleConfig",
    "TruthBatch",
    "svpwm_limit",
]
