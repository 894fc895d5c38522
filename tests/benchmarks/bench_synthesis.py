"""Synthesis service benchmark: manifest reads under load, concurrent compiles, paper A end to end.

    .venv/bin/python -m tests.benchmarks.bench_synthesis [--quick]

Three measurements, each against a real service (``python -m services.synthesis``) on loopback:

- ``manifest_get``: another process GETs one manifest at a paced 200 requests/s; latency percentiles
  measured by that client (target: p99 < 10 ms);
- ``concurrent_compiles``: 8 distinct specs (double-integrator MPCs with different input limits) posted
  at once to a 2-worker service; every one must succeed, and each law is checked here, independently of
  the service, against piqp at random parameters (``services.explicit.online.PointSolver``);
- ``paper_a``: the ``pmsm-empsc`` spec with the paper's defaults, from POST to ``succeeded``; the HTTP
  and job overhead is the end-to-end time minus the synthesis and validation times of the manifest.

``--quick`` (the smoke test): a 2 s load, 8 smaller compiles, and paper A at N_p = 2.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from services.explicit import MPQP, ExplicitLaw
from services.explicit.online import PointSolver
from tests.benchmarks import OUT_DIR, write_table
from tests.synthesis.problems import double_integrator_request
from tests.synthesis.server import REPO_ROOT, Server, wait_job
from tests.synthesis.test_api import TINY

RATE = 200.0
P99_TARGET_S = 0.010
LOAD_SECONDS = 10.0
QUICK_LOAD_SECONDS = 2.0
CONCURRENT = 8
CHECK_POINTS = 300
#: |law − piqp| accepted as agreement; piqp at eps 1e-11 itself scatters by ~1e-6 on these problems.
CORRECT_TOL = 1e-5
#: Bound of every wait for a compile (s).
COMPILE_TIMEOUT_S = 1800.0


def load(url: str, rate: float, seconds: float) -> dict:
    """Paced GETs of ``url`` from this process; run in a child by :func:`bench_manifest_get`."""
    latencies, errors = [], 0
    period = 1.0 / rate
    with httpx.Client(timeout=5.0) as client:
        client.get(url)  # connect once outside the measurement
        start = time.perf_counter()
        for k in range(int(rate * seconds)):
            delay = start + k * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            sent = time.perf_counter()
            status = client.get(url).status_code
            latencies.append(time.perf_counter() - sent)
            errors += status != 200
        elapsed = time.perf_counter() - start
    ms = np.array(latencies) * 1e3
    return {
        "requests": len(latencies),
        "errors": errors,
        "achieved_rate": len(latencies) / elapsed,
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def _load_from_another_process(url: str, seconds: float) -> dict:
    child = subprocess.run(
        [sys.executable, "-m", "tests.benchmarks.bench_synthesis", "--load", url, str(RATE), str(seconds)],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=seconds + 60,
    )
    if child.returncode != 0:
        raise RuntimeError(child.stderr)
    return json.loads(child.stdout)


def bench_manifest_get(folder: Path, seconds: float) -> dict:
    """The manifest GET under load, and /healthz the same way: the floor of the HTTP stack on this host,
    so that what the manifest adds can be told apart from what a busy machine adds to every request."""
    server = Server(store=folder / "store-get", log=folder / "get.log").start()
    try:
        with server.client() as client:
            job = wait_job(client, client.post("/v1/controllers", json=TINY).json())
        result = _load_from_another_process(
            f"{server.url}/v1/controllers/tiny/versions/{job['version']}", seconds
        )
        result["healthz_same_load"] = _load_from_another_process(f"{server.url}/healthz", seconds)
    finally:
        server.stop()
    result["meets_p99_target"] = result["p99_ms"] < P99_TARGET_S * 1e3 and result["errors"] == 0
    return result


def _law_error(law_json: dict, problem_spec: dict, seed: int) -> float:
    law = ExplicitLaw.from_dict(law_json)
    problem = MPQP(**{k: problem_spec[k] for k in ("H", "f", "F", "A", "b", "B", "theta_min", "theta_max")})
    oracle, rng, worst = PointSolver(problem), np.random.default_rng(seed), 0.0
    outputs = problem_spec.get("outputs") or list(range(problem.nz))
    for theta in rng.uniform(problem.theta_min, problem.theta_max, size=(CHECK_POINTS, problem.ntheta)):
        z, u = oracle(theta), law(theta)
        if (z is None) != (u is None):
            return float("inf")
        if z is not None:
            worst = max(worst, float(np.max(np.abs(np.asarray(u) - z[outputs]))))
    return worst


def bench_concurrent(folder: Path, horizon: int) -> dict:
    server = Server(store=folder / "store-many", log=folder / "many.log", workers=2).start()
    try:
        requests = [
            double_integrator_request(f"di-{k}", horizon, u_max=0.5 + 0.1 * k) for k in range(CONCURRENT)
        ]
        with server.client() as client:
            started = time.perf_counter()
            jobs = [client.post("/v1/controllers", json=r).json() for r in requests]
            jobs = [wait_job(client, job, COMPILE_TIMEOUT_S) for job in jobs]
            wall = time.perf_counter() - started
            results = []
            for request, job in zip(requests, jobs, strict=True):
                entry = {"name": request["name"], "state": job["state"], "error": job["error"]}
                if job["state"] == "succeeded":
                    base = f"/v1/controllers/{job['name']}/versions/{job['version']}"
                    manifest = client.get(base).json()
                    law_json = client.get(base + "/files/law.json").json()
                    entry.update(
                        n_regions=manifest["n_regions"],
                        synthesis_seconds=manifest["build"]["synthesis_seconds"],
                        service_worst_error=manifest["stats"]["validation"]["worst_abs_error"],
                        independent_worst_error=_law_error(law_json, request["spec"], seed=len(results)),
                    )
                entry["correct"] = (
                    job["state"] == "succeeded" and entry["independent_worst_error"] < CORRECT_TOL
                )
                results.append(entry)
    finally:
        server.stop()
    return {
        "compiles": len(results),
        "all_correct": all(r["correct"] for r in results),
        "wall_seconds": wall,
        "distinct_versions": len({(r["name"]) for r in results}),
        "jobs": results,
    }


def bench_paper_a(folder: Path, spec: dict) -> dict:
    server = Server(store=folder / "store-a", log=folder / "a.log").start()
    try:
        with server.client() as client:
            # A first compile warms the worker (process start, imports), so only the compile is timed.
            wait_job(client, client.post("/v1/controllers", json=TINY).json())
            started = time.perf_counter()
            reply = client.post(
                "/v1/controllers", json={"name": "paper-a-empsc", "kind": "pmsm-empsc", "spec": spec}
            )
            job = wait_job(client, reply.json(), COMPILE_TIMEOUT_S)
            end_to_end = time.perf_counter() - started
            result = {
                "spec": spec,
                "state": job["state"],
                "error": job["error"],
                "end_to_end_seconds": end_to_end,
            }
            if job["state"] == "succeeded":
                manifest = client.get(job["links"]["artefact"]).json()
                inside = manifest["build"]["synthesis_seconds"] + manifest["build"]["validation_seconds"]
                result.update(
                    n_regions=manifest["n_regions"],
                    n_laws=manifest["n_laws"],
                    depth=manifest["depth"],
                    synthesis_seconds=manifest["build"]["synthesis_seconds"],
                    validation_seconds=manifest["build"]["validation_seconds"],
                    validation=manifest["stats"]["validation"],
                    overhead_seconds=end_to_end - inside,
                )
    finally:
        server.stop()
    return result


def _table(results: dict, quick: bool) -> None:
    get, many, paper = results["manifest_get"], results["concurrent_compiles"], results["paper_a"]
    nan = float("nan")
    rows = [
        {
            "measurement": "manifest GET p50 / p99 (ms)",
            "value": f"{get['p50_ms']:.2f} / {get['p99_ms']:.2f}",
            "target": f"p99 < {P99_TARGET_S * 1e3:g} at {RATE:g}/s",
            "ok": get["meets_p99_target"],
        },
        {
            "measurement": "/healthz same load p50 / p99 (ms)",
            "value": f"{get['healthz_same_load']['p50_ms']:.2f} / {get['healthz_same_load']['p99_ms']:.2f}",
            "target": "floor of the HTTP stack",
            "ok": None,
        },
        {
            "measurement": f"{many['compiles']} concurrent compiles (s, all correct)",
            "value": f"{many['wall_seconds']:.2f}",
            "target": "all correct",
            "ok": many["all_correct"],
        },
        {
            "measurement": "paper A end to end / synthesis (s)",
            "value": f"{paper['end_to_end_seconds']:.2f} / {paper.get('synthesis_seconds', nan):.2f}",
            "target": f"overhead {paper.get('overhead_seconds', nan):.2f} s",
            "ok": paper["state"] == "succeeded",
        },
    ]
    write_table(
        "synthesis" + ("_quick" if quick else ""),
        ["measurement", "value", "target", "ok"],
        rows,
        out_dir=None if quick else OUT_DIR,
    )


def main(quick: bool = False) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-synthesis-") as tmp:
        folder = Path(tmp)
        results = {
            "manifest_get": bench_manifest_get(folder, QUICK_LOAD_SECONDS if quick else LOAD_SECONDS),
            "concurrent_compiles": bench_concurrent(folder, horizon=2 if quick else 4),
            "paper_a": bench_paper_a(folder, {"N_p": 2} if quick else {}),
        }
    _table(results, quick)
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="a smoke test: short load, small problems")
    parser.add_argument("--load", nargs=3, metavar=("URL", "RATE", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.load:
        print(json.dumps(load(args.load[0], float(args.load[1]), float(args.load[2]))))
        sys.exit(0)
    out = main(quick=args.quick)
    print(json.dumps(out, indent=2, default=str))
    ok = out["manifest_get"]["meets_p99_target"] and out["concurrent_compiles"]["all_correct"]
    sys.exit(0 if ok or args.quick else 1)
