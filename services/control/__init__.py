"""Speed controllers and metrics of paper A, as pure numerics: PI, PDOB + EMPSC, online MPC, MPC-ESO."""

from .empsc import APPLIED_OUTPUTS, SIGMA_NAMES, SigmaBox, SigmaOutOfRangeError, build_empsc_problem
from .eso import ExtendedStateObserver
from .mpc import EMPSCController, MPCESOController, OnlineMPCController, OnlineQP
from .params import PAPER_A, TAU_RATED, PaperAParameters
from .pdob import PDOB
from .pi import PISpeedController

__all__ = [
    "APPLIED_OUTPUTS",
    "EMPSCController",
    "ExtendedStateObserver",
    "MPCESOController",
    "OnlineMPCController",
    "OnlineQP",
    "PAPER_A",
    "PDOB",
    "PISpeedController",
    "PaperAParameters",
    "SIGMA_NAMES",
    "SigmaBox",
    "SigmaOutOfRangeError",
    "TAU_RATED",
    "build_empsc_problem",
]
