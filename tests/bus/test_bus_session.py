"""Real Zenoh sessions between separate processes with the default loopback peer configuration."""

from __future__ import annotations

import argparse
import json
import os

import zenoh

from services.bus import add_zenoh_arguments, config_from_args, peer_config, receive_threads, resolve_config
from services.bus._settings import ENV_ZENOH_RUNTIME
from tests.bus.processes import free_port, wait_for

#: Messages each listener must receive, and its bound on the wait (s).
COUNT = 20
LISTEN_TIMEOUT_S = 20.0


def test_default_config_is_a_loopback_peer_without_multicast():
    config = peer_config(port=7999)
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    endpoints = [*json.loads(config.get_json("listen/endpoints")),
                 *json.loads(config.get_json("connect/endpoints"))]
    assert endpoints and all(e.startswith("tcp/127.0.0.1:") for e in endpoints)


def test_environment_selects_port_and_file(monkeypatch, tmp_path):
    monkeypatch.setenv("EMPC_ZENOH_PORT", "7123")
    assert "tcp/127.0.0.1:7123" in json.loads(resolve_config().get_json("connect/endpoints"))
    path = tmp_path / "c.json5"
    path.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7124"] } }')
    monkeypatch.setenv("EMPC_ZENOH_CONFIG", str(path))
    assert json.loads(resolve_config().get_json("mode")) == "client"


def test_three_peers_form_a_mesh_without_router_or_multicast(processes):
    # The first listener holds the rendezvous port; the second listener only learns of the
    # publisher through gossip, so it receiving everything shows the mesh.
    env = {"EMPC_ZENOH_PORT": str(free_port())}
    listeners = []
    for name in ("first", "second"):
        child = processes.python("tests/bus/peer_node.py", "listen", "d1", str(COUNT), str(LISTEN_TIMEOUT_S),
                                 env=env, name=name)
        wait_for(lambda c=child: "ready" in processes.output(c), 15.0, f"{name} listener")
        listeners.append(child)
    # Publish longer than COUNT periods: the first messages may precede discovery.
    processes.python("tests/bus/peer_node.py", "publish", "d1", str(20 * COUNT), "0.02", env=env,
                     name="publisher")
    for child in listeners:
        assert child.wait(timeout=LISTEN_TIMEOUT_S + 10) == 0, processes.errors(child)
        lines = processes.output(child).split("\n")[1:COUNT + 1]
        assert all(line.startswith("Measurement ") for line in lines)
        seqs = [int(line.split()[1]) for line in lines]
        assert seqs == list(range(seqs[0], seqs[0] + COUNT))


def test_a_session_opens_with_the_default_config():
    with zenoh.open(peer_config(port=free_port())) as session:
        assert str(session.zid())


def test_low_latency_option_sets_the_transport_and_turns_qos_off():
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    config = config_from_args(parser.parse_args(["--zenoh-port", "7125", "--zenoh-low-latency"]))
    assert json.loads(config.get_json("transport/unicast/lowlatency")) is True
    assert json.loads(config.get_json("transport/unicast/qos/enabled")) is False
    plain = config_from_args(parser.parse_args(["--zenoh-port", "7125"]))
    assert json.loads(plain.get_json("transport/unicast/lowlatency")) is False


def test_rx_threads_option_sizes_zenohs_receiving_runtime_unless_the_environment_does(monkeypatch):
    monkeypatch.delenv(ENV_ZENOH_RUNTIME, raising=False)
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser, rx_threads=1)
    config_from_args(parser.parse_args(["--zenoh-port", "7125"]))
    assert os.environ[ENV_ZENOH_RUNTIME] == "(rx: (worker_threads: 1))"
    # the user's own setting wins over the option
    monkeypatch.setenv(ENV_ZENOH_RUNTIME, "(rx: (worker_threads: 3))")
    assert receive_threads(1) is False
    assert os.environ[ENV_ZENOH_RUNTIME] == "(rx: (worker_threads: 3))"
