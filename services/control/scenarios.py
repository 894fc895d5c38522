"""Paper A's test scenarios and the speed controllers by their CLI names.

:mod:`services.control.simulation` runs one scenario; this module names the scenarios of paper A's
Section VI (Table 5, the step test, the load test), builds a controller from its CLI name, and gets
the explicit EMPSC law in the cheapest way that is still exact:

1. the shipped artefact ``artefacts/paper-a-empsc`` (verified by the store), when its mp-QP is the one
   :func:`services.control.empsc.build_empsc_problem` builds for these parameters;
2. else a law compiled earlier and cached in ``out/laws/`` under the sha256 of its mp-QP;
3. else compiled now with :func:`services.explicit.solve` and written to that cache (the law file
   carries its search tree, so a cached law is evaluated without rebuilding the tree).

SI inside; rpm appears only in the scenario fields named ``*_rpm``, which the runner converts.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from services.explicit.problem import MPQP

from .base import SpeedController
from .empsc import APPLIED_OUTPUTS, build_empsc_problem
from .mpc import EMPSCController, MPCESOController, OnlineMPCController, OnlineQP
from .params import PAPER_A, TUNED_EMPSC, PaperAParameters
from .pi import PISpeedController

if TYPE_CHECKING:  # the compiler core is imported only where a law is loaded or compiled
    from services.explicit.law import ExplicitLaw

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
#: Where compiled laws are cached (never committed: out/ is the build output).
LAW_CACHE_DIR = REPO_ROOT / "out" / "laws"
#: The shipped artefact of paper A's EMPSC (services.synthesis.seeds).
EMPSC_ARTEFACT = "paper-a-empsc"
#: The shipped artefact of our tuned EMPSC (params.TUNED_EMPSC).
TUNED_ARTEFACT = "paper-a-empsc-tuned"
#: Controllers by CLI name. "empsc" has paper A's tuning, "empsc-tuned" ours (params.TUNED_EMPSC);
#: "online-mpc" is the paper-tuned EMPSC with piqp in place of the explicit law.
CONTROLLERS = ("pi", "empsc", "empsc-tuned", "online-mpc", "mpc-eso")
#: The explicit-law controllers: their parameters and the artefact that may hold their law.
EXPLICIT_CONTROLLERS = {"empsc": (PAPER_A, EMPSC_ARTEFACT), "empsc-tuned": (TUNED_EMPSC, TUNED_ARTEFACT)}
#: The oracle: the explicit and the online solution must agree to this (issue 3), in A.
ORACLE_TOLERANCE = 1e-6
#: Two mp-QPs are the same problem when their matrices agree to this (JSON round-trips are exact; this
#: only absorbs a different summation order in a rebuilt problem).
PROBLEM_ATOL = 1e-12

# -- paper A, Section VI ---------------------------------------------------------------------------
#: Table 5: steady-state speeds (rpm).
TABLE5_SPEEDS_RPM = (300.0, 1200.0, 2000.0, 3000.0)
#: Simulated time of a steady-state run (s) and the start of its steady window (s): every controller
#: has settled by 0.4 s at 2000 rpm, so [1, 3) s is 2 s of steady state (the calibration's window).
STEADY_DURATION = 3.0
STEADY_FROM = 1.0
#: The step test: standstill to 2000 rpm at t = 0 (it is the 2000 rpm Table 5 run).
STEP_SPEED_RPM = 2000.0
#: One seed for the drive's noise in every run, so controllers see the same plant and noise.
DRIVE_SEED = 0


@dataclass(frozen=True)
class Scenario:
    """A step from standstill to speed_rpm at t = 0, with an optional load T_L on [load_from, load_to)."""

    speed_rpm: float
    duration: float
    load_nm: float = 0.0
    load_from: float | None = None
    load_to: float | None = None


#: The load test: 0.1 Nm from 7 s to 9 s at 2000 rpm, in a 10 s run.
LOAD_TEST = Scenario(speed_rpm=2000.0, duration=10.0, load_nm=0.1, load_from=7.0, load_to=9.0)


# -- the explicit law ------------------------------------------------------------------------------

def problem_digest(problem: MPQP, outputs: tuple[int, ...] = APPLIED_OUTPUTS) -> str:
    """sha256 of an mp-QP's matrices and the applied outputs: the cache key of its law."""
    digest = hashlib.sha256()
    for name in ("H", "f", "F", "A", "b", "B", "theta_min", "theta_max", "A_theta", "b_theta"):
        value = getattr(problem, name)
        array = np.zeros(0) if value is None else np.ascontiguousarray(value, dtype=float)
        digest.update(name.encode() + str(array.shape).encode() + array.tobytes())
    digest.update(repr(tuple(outputs)).encode())
    return digest.hexdigest()


def same_problem(a: MPQP, b: MPQP) -> bool:
    """Whether two mp-QPs have the same matrices (to PROBLEM_ATOL) and shapes."""
    for name in ("H", "f", "F", "A", "b", "B", "theta_min", "theta_max"):
        x, y = np.asarray(getattr(a, name), float), np.asarray(getattr(b, name), float)
        if x.shape != y.shape or not np.allclose(x, y, rtol=0.0, atol=PROBLEM_ATOL):
            return False
    return True


@dataclass(frozen=True)
class LawSource:
    """An explicit law and where it came from ("artefact NAME@VERSION", "cache FILE" or "compiled")."""

    law: ExplicitLaw
    origin: str
    label: str


def _from_artefact(problem: MPQP, name: str) -> LawSource | None:
    from services.explicit.law import ExplicitLaw
    from services.synthesis import ArtefactStore, NotFoundError
    from services.synthesis._settings import DEFAULT_STORE, LAW_FILE

    try:
        store = ArtefactStore(DEFAULT_STORE, recover=False)
        loaded = store.load(name, "latest")
    except (NotFoundError, OSError):
        return None
    law = ExplicitLaw.from_dict(json.loads(loaded.files[LAW_FILE]))
    if tuple(law.outputs) != tuple(APPLIED_OUTPUTS) or not same_problem(law.problem, problem):
        return None  # compiled for other parameters: not this controller's law
    version = loaded.manifest["version"]
    return LawSource(law, f"artefact {loaded.path}", f"{name}@{version}")


def _write_atomically(path: pathlib.Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as handle:
        handle.write(text)
    os.chmod(tmp, 0o644)  # mkstemp makes it private; the cache is for every user of the checkout
    os.replace(tmp, path)  # two processes compiling the same law leave one whole file, never a torn one


def empsc_law(
    params: PaperAParameters = PAPER_A,
    cache_dir: pathlib.Path = LAW_CACHE_DIR,
    use_artefact: bool = True,
    report: Callable[[str], None] | None = None,
    artefact: str = EMPSC_ARTEFACT,
) -> LawSource:
    """The explicit EMPSC law for ``params``: shipped ``artefact``, else the cache, else compiled (cached)."""
    from services.explicit import solve
    from services.explicit.law import ExplicitLaw

    problem = build_empsc_problem(params)
    if use_artefact:
        found = _from_artefact(problem, artefact)
        if found is not None:
            return found
    digest = problem_digest(problem)
    path = cache_dir / f"empsc-{digest[:16]}.json"
    label = f"empsc@sha256:{digest[:12]}"
    if path.is_file():
        return LawSource(ExplicitLaw.from_dict(json.loads(path.read_text())), f"cache {path}", label)
    if report is not None:
        report(f"compiling the EMPSC law (N_p = {params.N_p}) and its search tree; cached in {path}")
    law = solve(problem, outputs=APPLIED_OUTPUTS)
    _write_atomically(path, json.dumps(law.to_dict()))  # to_dict builds the tree, so the cache holds it
    return LawSource(law, "compiled", label)


class CheckedLaw:
    """The explicit law, with piqp solving the same QP beside it on every call: the oracle of issue 3.

    Returns the explicit law's output (the controller applies it), and records the largest
    |explicit − online| over the applied outputs [u_c*, U*_0] and over the applied current
    i_q_ref = U*_0 − u_c* (38).
    """

    def __init__(self, law: Callable[[np.ndarray], np.ndarray | None], problem: MPQP) -> None:
        self.law = law
        self.online = OnlineQP(problem)
        self.calls = 0
        self.worst = 0.0
        self.worst_sigma: np.ndarray | None = None
        self.online_failures = 0

    def __call__(self, sigma: np.ndarray) -> np.ndarray | None:
        z = self.law(sigma)
        reference = self.online(sigma)
        self.calls += 1
        if reference is None:
            self.online_failures += 1
        elif z is not None:
            applied = np.asarray(reference)[list(APPLIED_OUTPUTS)]
            z = np.asarray(z, dtype=float)
            # a law over the applied outputs returns just those; a full optimiser returns all of z
            mine = z if z.size == applied.size else z[list(APPLIED_OUTPUTS)]
            gap = max(float(np.max(np.abs(mine - applied))),
                      abs(float((mine[1] - mine[0]) - (applied[1] - applied[0]))))
            if gap > self.worst:
                self.worst, self.worst_sigma = gap, np.array(sigma)
        return z

    def summary(self) -> dict:
        """Periods checked, the worst difference (A), and whether it is within ORACLE_TOLERANCE."""
        return {
            "periods": self.calls,
            "worst_abs_diff": self.worst,
            "tolerance": ORACLE_TOLERANCE,
            "agree": self.worst <= ORACLE_TOLERANCE and self.online_failures == 0,
            "online_failures": self.online_failures,
            "worst_sigma": None if self.worst_sigma is None else self.worst_sigma.tolist(),
        }


@dataclass
class BuiltController:
    """A controller ready for :func:`services.control.simulation.run_scenario`, with its provenance."""

    name: str
    controller: SpeedController
    label: str
    law_origin: str | None = None
    oracle: CheckedLaw | None = None


def make_controller(
    name: str,
    params: PaperAParameters = PAPER_A,
    check_online: bool = False,
    law: LawSource | None = None,
    report: Callable[[str], None] | None = None,
) -> BuiltController:
    """The controller of CLI name ``name`` (one of CONTROLLERS), with paper A's parameters.

    For ``empsc`` and ``empsc-tuned`` (EXPLICIT_CONTROLLERS, whose parameters replace ``params``) the
    explicit law comes from :func:`empsc_law` unless ``law`` is given; with ``check_online`` every
    period is also solved by piqp and compared (:class:`CheckedLaw`).
    """
    if name == "pi":
        return BuiltController(name, PISpeedController(params), "pi")
    if name == "online-mpc":
        return BuiltController(name, OnlineMPCController(params), "online-mpc@piqp")
    if name == "mpc-eso":
        return BuiltController(name, MPCESOController(params), "mpc-eso@piqp")
    if name in EXPLICIT_CONTROLLERS:
        params, artefact = EXPLICIT_CONTROLLERS[name]
        source = law if law is not None else empsc_law(params, report=report, artefact=artefact)
        problem = build_empsc_problem(params)
        oracle = CheckedLaw(source.law, problem) if check_online else None
        controller = EMPSCController(oracle if oracle is not None else source.law, problem, params)
        return BuiltController(name, controller, source.label, source.origin, oracle)
    raise ValueError(f"unknown controller {name!r}: choose one of {', '.join(CONTROLLERS)}")
