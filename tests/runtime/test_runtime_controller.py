"""The runtime's controller, built from an artefact alone: loading, verification, input checks, σ box."""

from __future__ import annotations

import json
import math
import shutil
import time

import numpy as np
import pytest
import zenoh

from services.bus import Measurement, peer_config
from services.control import EMPSCController
from services.control.base import SpeedSample
from services.explicit import ExplicitLaw
from services.runtime.artefacts import (
    ArtefactUnavailable,
    ControllerRef,
    load_from_store,
    load_over_http,
    load_over_zenoh,
    serve_artefacts,
)
from services.runtime.controller import build_controller
from services.runtime.process import free_port

OMEGA_REF = 209.4


def _m(seq: int, omega_m: float, i_q: float = 0.0, theta_e: float = 0.3) -> Measurement:
    return Measurement(seq=seq, t=seq * 5e-4, theta_e=theta_e, omega_m=omega_m, i_dq=(0.0, i_q))


def test_controller_parses(loop_store) -> None:
    assert ControllerRef.parse("a@3") == ControllerRef("a", "3")
    assert ControllerRef.parse("a") == ControllerRef("a", "latest")
    with pytest.raises(ValueError):
        ControllerRef.parse("@3")


def test_built_controller_is_the_offline_empsc_inside_the_box(loop_store) -> None:
    store, labels = loop_store
    loaded = load_from_store(store, ControllerRef.parse(labels[0]))
    runtime = build_controller(loaded)
    assert runtime.label == labels[0]
    # The offline controller on the same law and parameters: identical commands on the same inputs.
    law = ExplicitLaw.from_dict(json.loads(loaded.files["law.json"]))
    offline = EMPSCController(law, law.problem, runtime.params)
    rng = np.random.default_rng(1)
    for k in range(200):
        # a slow ramp with a little noise: σ stays inside the box, where the offline controller works
        omega = 50.0 + 0.02 * k + 0.01 * rng.standard_normal()
        m = _m(k, omega, theta_e=(0.05 * k) % (2 * math.pi))
        answer = runtime.answer(m, OMEGA_REF)
        expected = offline.update(SpeedSample(m.t, m.theta_e, m.omega_m, 0.0, 0.0), OMEGA_REF)
        assert not answer.saturated and not answer.safe
        assert answer.i_q_ref == expected


@pytest.mark.parametrize(
    ("omega_m", "i_q", "theta_e", "words"),
    [
        (math.nan, 0.0, 0.1, "omega_m = nan is not finite"),
        (10.0, math.inf, 0.1, "i_q = inf is not finite"),
        (1e5, 0.0, 0.1, "omega_m"),
        (10.0, 100.0, 0.1, "i_dq"),
        (10.0, 0.0, 1e3, "theta_e"),
    ],
)
def test_implausible_measurements_are_rejected(loop_store, omega_m, i_q, theta_e, words) -> None:
    store, labels = loop_store
    runtime = build_controller(load_from_store(store, ControllerRef.parse(labels[0])))
    answer = runtime.answer(_m(0, omega_m, i_q, theta_e), OMEGA_REF)
    assert answer.safe and answer.i_q_ref == 0.0 and words in answer.reason


def test_sigma_outside_the_box_is_saturated_and_flagged(loop_store) -> None:
    store, labels = loop_store
    runtime = build_controller(load_from_store(store, ControllerRef.parse(labels[0])))
    box_max = runtime.controller.problem.theta_max
    omega = 1.1 * box_max[2]  # x beyond its range, still a plausible speed
    answer = runtime.answer(_m(0, omega), OMEGA_REF)
    assert answer.saturated and not answer.safe
    sigma = runtime.controller.last_sigma
    assert sigma[2] == box_max[2]  # projected onto the box
    assert abs(answer.i_q_ref) <= runtime.params.i_q_max


def test_tampered_law_is_refused_with_the_file_named(loop_store, tmp_path) -> None:
    store, labels = loop_store
    copy = tmp_path / "store"
    shutil.copytree(store, copy)
    name, version = labels[0].split("@")
    law = copy / name / version / "law.json"
    law.write_bytes(law.read_bytes()[:-2] + b" \n")
    with pytest.raises(ArtefactUnavailable, match="refusing artefact .*law.json"):
        load_from_store(copy, ControllerRef.parse(labels[0]))


def test_unknown_version_names_the_store(loop_store) -> None:
    store, _ = loop_store
    with pytest.raises(ArtefactUnavailable, match="not found"):
        load_from_store(store, ControllerRef("loop-test", "99"))


def test_artefact_over_zenoh_is_verified_like_the_store(loop_store) -> None:
    store, labels = loop_store
    port = free_port()
    with zenoh.open(peer_config(port)) as server, zenoh.open(peer_config(port)) as client:
        queryable = serve_artefacts(server, store)
        try:
            ref = ControllerRef.parse(labels[1])
            fetched = None
            for _ in range(50):  # the two peers find each other within a few hundred ms
                try:
                    fetched = load_over_zenoh(client, ref)
                    break
                except ArtefactUnavailable as error:
                    if "no artefact server answered" not in str(error):
                        raise
                    time.sleep(0.1)
            assert fetched is not None
            local = load_from_store(store, ref)
            assert fetched.files == local.files and fetched.manifest == local.manifest
            latest = load_over_zenoh(client, ControllerRef("loop-test"))
            assert latest.manifest["version"] == local.manifest["version"]
            with pytest.raises(ArtefactUnavailable, match="has no version 99|no version"):
                load_over_zenoh(client, ControllerRef("loop-test", "99"))
        finally:
            queryable.undeclare()


def test_artefact_over_http_from_the_synthesis_service(loop_store, tmp_path) -> None:
    from tests.synthesis.server import Server

    store, labels = loop_store
    server = Server(store=store, log=tmp_path / "synthesis.log")
    try:
        server.start()
        fetched = load_over_http(server.url, ControllerRef.parse(labels[0]))
        local = load_from_store(store, ControllerRef.parse(labels[0]))
        assert fetched.files == local.files and fetched.manifest == local.manifest
        assert build_controller(fetched).label == labels[0]
        with pytest.raises(ArtefactUnavailable, match="HTTP 404"):
            load_over_http(server.url, ControllerRef("loop-test", "99"))
    finally:
        server.stop()
