"""The HTTP API against a real service on loopback: jobs, browsing, determinism, validation errors."""

from __future__ import annotations

import json
import time

import httpx

from .problems import double_integrator_request
from .server import wait_job

#: /healthz must answer within this while a compile runs (issue 4).
HEALTHZ_LIMIT_S = 0.050

TINY = {
    "name": "tiny",
    "kind": "mpqp",
    "spec": {
        "H": [[2.0, 0.0], [0.0, 1.0]],
        "f": [0.0, 0.0],
        "F": [[1.0, 0.0], [0.0, 1.0]],
        "A": [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]],
        "b": [1.0, 1.0, 1.0, 1.0],
        "B": [[0.0, 0.0]] * 4,
        "theta_min": [-3.0, -3.0],
        "theta_max": [3.0, 3.0],
        "outputs": [0],
    },
}


def _compile(client: httpx.Client, request: dict) -> dict:
    reply = client.post("/v1/controllers", json=request)
    assert reply.status_code == 202, reply.text
    assert reply.headers["Location"] == f"/v1/jobs/{reply.json()['job']}"
    return wait_job(client, reply.json())


def test_compile_browse_and_dedupe(server):
    with server.client() as client:
        job = _compile(client, TINY)
        assert job["state"] == "succeeded", job
        assert job["progress"] == 9 and job["version"] == 1 and not job["reused"]
        manifest = client.get("/v1/controllers/tiny/versions/1").json()
        assert manifest["n_regions"] == 9 and manifest["depth"] >= 1 and manifest["version"] == 1
        assert manifest["stats"]["validation"]["worst_abs_error"] < 1e-6
        assert set(manifest["files"]) == {"law.json", "runtime.json", "controller.c", "controller.h"}
        assert client.get("/v1/controllers/tiny/versions/latest").json() == manifest
        header = client.get("/v1/controllers/tiny/versions/1/files/controller.h")
        assert header.status_code == 200 and "controller_evaluate" in header.text
        law = client.get("/v1/controllers/tiny/versions/latest/files/law.json").json()
        assert len(law["regions"]) == 9
        listing = client.get("/v1/controllers").json()["controllers"]
        assert {"name": "tiny", "versions": [1], "latest": 1} in listing
        assert client.get("/v1/controllers/tiny").json()["latest"] == 1

        # The same spec again: stored once, the existing version comes back at once.
        again = client.post("/v1/controllers", json=TINY).json()
        assert again["state"] == "succeeded" and again["reused"] and again["version"] == 1
        assert again["progress"] == 9
        # A spec with only its defaults spelled out is the same spec.
        spelled = json.loads(json.dumps(TINY))
        spelled["spec"]["limits"] = {"max_regions": 20000}
        assert client.post("/v1/controllers", json=spelled).json()["version"] == 1
        assert client.get("/v1/controllers/tiny").json()["versions"] == [1]


def test_bad_specs_get_422_with_the_field_path(server):
    with server.client() as client:

        def errors(request: dict) -> list:
            reply = client.post("/v1/controllers", json=request)
            assert reply.status_code == 422, reply.text
            return [e["loc"] for e in reply.json()["detail"]]

        spec = TINY["spec"]
        assert ["body", "spec", "H"] in errors({**TINY, "spec": {**spec, "H": [[1, 2], [3, 4]]}})
        assert ["body", "spec", "H", 0, 1] in errors({**TINY, "spec": {**spec, "H": [[1, "x"], [0, 1]]}})
        assert ["body", "spec", "theta_max"] in errors({**TINY, "spec": {**spec, "theta_max": [-4, 3]}})
        assert ["body", "spec", "F"] in errors({**TINY, "spec": {**spec, "F": [[1.0]]}})
        assert ["body", "spec", "outputs"] in errors({**TINY, "spec": {**spec, "outputs": [5]}})
        assert ["body", "spec", "bogus"] in errors({**TINY, "spec": {**spec, "bogus": 1}})
        assert ["body", "spec", "limits", "max_regions"] in errors(
            {**TINY, "spec": {**spec, "limits": {"max_regions": 0}}}
        )
        assert ["body", "kind"] in errors({**TINY, "kind": "no-such-kind"})
        for bad_name in ("../etc", "a/b", "x\u0000y", "tab\tname", "", "UPPER", "é"):
            assert ["body", "name"] in errors({**TINY, "name": bad_name})
        nan = (
            '{"name": "n", "kind": "mpqp", "spec": {"H": [[NaN]], "f": [0], "F": [[1]], '
            '"theta_min": [0], "theta_max": [1]}}'
        )
        reply = client.post("/v1/controllers", content=nan, headers={"content-type": "application/json"})
        assert reply.status_code == 422
        reply = client.post(
            "/v1/controllers", content=b"{not json", headers={"content-type": "application/json"}
        )
        assert reply.status_code == 422


def test_missing_things_are_404(server):
    with server.client() as client:
        assert client.get("/v1/controllers/nothing-here").status_code == 404
        assert client.get("/v1/controllers/nothing-here/versions/latest").status_code == 404
        assert client.get("/v1/jobs/" + "0" * 32).status_code == 404
        _compile(client, TINY)
        assert client.get("/v1/controllers/tiny/versions/99").status_code == 404
        assert client.get("/v1/controllers/tiny/versions/1/files/secret.txt").status_code == 404
        assert client.get("/v1/controllers/tiny/versions/1/files/..%2F..%2Fmanifest.json").status_code in (
            404,
            422,
        )
        assert client.get("/v1/controllers/..%2F..%2Fetc/versions/1").status_code in (404, 422)


def test_body_size_is_limited(server):
    with server.client() as client:
        big = b'{"name": "big", "kind": "mpqp", "spec": {"H": [' + b"1.0," * 1_000_000 + b"1.0]}}"
        assert (
            client.post(
                "/v1/controllers", content=big, headers={"content-type": "application/json"}
            ).status_code
            == 413
        )

        def chunks():  # no Content-Length: the limit must hold on the streamed bytes too
            yield b'{"name": "big", "kind": "mpqp", "spec": {"H": ['
            for _ in range(100):
                yield b"1.0," * 10_000
            yield b"1.0]}}"

        assert (
            client.post(
                "/v1/controllers", content=chunks(), headers={"content-type": "application/json"}
            ).status_code
            == 413
        )


def test_limits_fail_cleanly(server):
    with server.client() as client:
        request = double_integrator_request("limited", 4)
        request["spec"]["limits"] = {"max_regions": 3}
        job = _compile(client, request)
        assert job["state"] == "failed"
        assert "max_regions" in job["error"] and "spec.limits" in job["error"]
        assert client.get("/v1/controllers/limited").status_code == 404


def test_progress_events_and_healthz_during_a_compile(server):
    with server.client() as client:
        # A fourth-order integrator MPC (1097 regions): about 5 s of compile, partition and tree, on this
        # machine. The triple integrator of N = 7 that served before compiles in under a second since the
        # solver's point solves were compiled, too short to sample /healthz ten times.
        reply = client.post("/v1/controllers", json=double_integrator_request("slow", 9, order=4))
        job = reply.json()
        url = f"/v1/jobs/{job['job']}"
        deadline = time.monotonic() + 60
        while client.get(url).json()["state"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.02)
        latencies = []  # only samples taken with the compile running before and after them
        while len(latencies) < 30 and time.monotonic() < deadline:
            started = time.perf_counter()
            assert client.get("/healthz").status_code == 200
            elapsed = time.perf_counter() - started
            if client.get(url).json()["state"] != "running":
                break
            latencies.append(elapsed)
            time.sleep(0.02)
        assert len(latencies) >= 10, "the compile ended before /healthz could be sampled"
        # One sample may be late when other processes load the shared 2-core machine; the rest may not.
        slow = sorted(latencies)[-2]
        assert slow < HEALTHZ_LIMIT_S, (
            f"/healthz latencies during a compile (ms): {[round(x * 1e3, 1) for x in latencies]}"
        )

        events = []
        with client.stream("GET", job["links"]["events"]) as stream:
            assert stream.headers["content-type"].startswith("text/event-stream")
            for line in stream.iter_lines():
                if line.startswith("data: "):
                    events.append(json.loads(line[6:]))
        assert events[-1]["state"] == "succeeded", events[-1]
        progress = [e["progress"] for e in events]
        assert progress == sorted(progress) and progress[-1] > 0
        manifest = client.get(events[-1]["links"]["artefact"]).json()
        assert events[-1]["progress"] == manifest["n_regions"]


def test_a_tampered_version_is_refused_over_http(server):
    with server.client() as client:
        request = {**TINY, "name": "tampered"}
        job = _compile(client, request)
        base = f"/v1/controllers/tampered/versions/{job['version']}"
        assert client.get(base).status_code == 200  # verified and cached by the service
        source = server.store / "tampered" / str(job["version"]) / "controller.c"
        source.write_text(source.read_text().replace("return", "return 1 +", 1))
        for url in (base, base + "/files/controller.c", base + "/files/manifest.json"):
            reply = client.get(url)
            if url.endswith("manifest.json"):
                assert reply.status_code == 200  # the manifest itself is intact
                continue
            assert reply.status_code == 409, (url, reply.text)
            assert "controller.c does not match its sha256" in reply.json()["detail"]
