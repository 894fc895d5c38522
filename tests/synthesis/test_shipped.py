"""The artefacts shipped in artefacts/: intact, loadable, and reproduced byte for byte by a rebuild."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.control.empsc import SIGMA_NAMES
from services.explicit import ExplicitLaw
from services.synthesis._settings import DEFAULT_STORE
from services.synthesis.rebuild import check_seeds
from services.synthesis.seeds import SEEDS
from services.synthesis.store import ArtefactStore


@pytest.fixture(scope="module")
def shipped() -> ArtefactStore:
    return ArtefactStore(DEFAULT_STORE)


def test_every_seed_is_shipped_and_intact(shipped):
    for name in SEEDS:
        assert shipped.versions(name), f"{name} is not shipped; run `empc artefacts rebuild`"
    assert all(error is None for versions in shipped.verify_all().values() for error in versions.values())


def test_paper_a_artefact_runs_from_its_files(shipped):
    loaded = shipped.load("paper-a-empsc", "latest")
    runtime = json.loads(loaded.files["runtime.json"])
    assert runtime["sigma"]["names"] == list(SIGMA_NAMES) and runtime["sample_time"] == 0.5e-3
    law = ExplicitLaw.from_dict(json.loads(loaded.files["law.json"]))
    assert law.n_regions == loaded.manifest["n_regions"] and law.depth == loaded.manifest["depth"]
    # At rest at the reference speed, with no disturbance, no observer error: i_q_ref = U_0 − u_c ≈ 0
    # up to the friction torque F ω / K_t.
    omega = 200.0
    u_c, U_0 = law(np.array([0.0, omega, omega, 0.0, 0.0, 0.0]))
    assert u_c == pytest.approx(0.0, abs=1e-9)
    assert abs(U_0 - u_c) < 5.0
    assert loaded.manifest["stats"]["validation"]["uncovered"] == 0


@pytest.mark.slow
def test_a_rebuild_is_byte_identical(shipped, tmp_path):
    assert check_seeds(shipped, tmp_path) == []
