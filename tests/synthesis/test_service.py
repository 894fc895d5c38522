"""The service as a process: bearer tokens, closed reads, and jobs that a restart interrupted."""

from __future__ import annotations

import time

from .conftest import TOKEN
from .problems import double_integrator_request
from .server import wait_job
from .test_api import TINY


def test_mutations_need_the_token_when_one_is_set(start_server):
    server = start_server(env={"EMPC_API_TOKEN": TOKEN})
    with server.client() as anonymous, server.client("wrong-token") as wrong, server.client(TOKEN) as owner:
        for client in (anonymous, wrong):
            reply = client.post("/v1/controllers", json=TINY)
            assert reply.status_code == 401 and reply.headers["www-authenticate"] == "Bearer"
        job = wait_job(owner, owner.post("/v1/controllers", json=TINY).json())
        assert job["state"] == "succeeded"
        # Reads stay open by default.
        assert anonymous.get("/v1/controllers/tiny/versions/latest").status_code == 200
        assert anonymous.get(f"/v1/jobs/{job['job']}").status_code == 200


def test_reads_can_be_closed(start_server):
    server = start_server(env={"EMPC_API_TOKEN": TOKEN, "EMPC_READS_REQUIRE_TOKEN": "1"})
    with server.client() as anonymous, server.client(TOKEN) as owner:
        assert anonymous.get("/v1/controllers").status_code == 401
        assert anonymous.get("/v1/kinds").status_code == 401
        assert owner.get("/v1/controllers").status_code == 200
        assert anonymous.get("/healthz").status_code == 200  # liveness stays open for the supervisor


def test_a_restart_reports_interrupted_jobs_as_failed(start_server, tmp_path):
    store = tmp_path / "store"
    first = start_server(store=store)
    with first.client() as client:
        running = client.post("/v1/controllers", json=double_integrator_request("long", 10, order=3)).json()
        queued = client.post("/v1/controllers", json=double_integrator_request("later", 7, order=3)).json()
        deadline = time.monotonic() + 60
        while client.get(f"/v1/jobs/{running['job']}").json()["state"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert client.get(f"/v1/jobs/{queued['job']}").json()["state"] == "queued"  # one worker
    first.kill()  # SIGKILL, service and workers: nothing gets to clean up

    second = start_server(store=store)
    with second.client() as client:
        for job, was in ((running, "running"), (queued, "queued")):
            reply = client.get(f"/v1/jobs/{job['job']}")
            assert reply.status_code == 200
            body = reply.json()
            assert body["state"] == "failed", body
            assert f"restarted while this job was {was}" in body["error"] and "POST" in body["error"]
        assert client.get("/v1/controllers/long").status_code == 404
        assert not list((store / ".tmp").glob("*")) if (store / ".tmp").exists() else True
        # The service works on: the same request compiles now.
        again = wait_job(
            client, client.post("/v1/controllers", json=double_integrator_request("later", 2)).json()
        )
        assert again["state"] == "succeeded"


def test_two_services_on_one_store_get_distinct_versions(start_server, tmp_path):
    store = tmp_path / "shared-store"
    servers = [start_server(store=store), start_server(store=store)]
    requests = [double_integrator_request("twin", 3, u_max=u) for u in (0.7, 0.9)]
    clients = [server.client() for server in servers]
    try:
        jobs = [
            client.post("/v1/controllers", json=r).json() for client, r in zip(clients, requests, strict=True)
        ]
        jobs = [wait_job(client, job) for client, job in zip(clients, jobs, strict=True)]
        assert [job["state"] for job in jobs] == ["succeeded", "succeeded"]
        assert sorted(job["version"] for job in jobs) == [1, 2]
        for client, job, request in zip(clients, jobs, requests, strict=True):
            manifest = client.get(f"/v1/controllers/twin/versions/{job['version']}").json()
            assert manifest["spec"]["b"] == request["spec"]["b"]  # each version holds its own spec
    finally:
        for client in clients:
            client.close()


def test_a_time_limit_fails_the_job_cleanly(server):
    request = double_integrator_request("hurried", 7, order=3)
    request["spec"]["limits"] = {"time_limit": 0.05}
    with server.client() as client:
        job = wait_job(client, client.post("/v1/controllers", json=request).json())
        assert job["state"] == "failed" and "time_limit" in job["error"], job
        assert client.get("/healthz").status_code == 200
