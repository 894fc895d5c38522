"""deploy/: every Zenoh configuration loads and opens a session; mutual TLS and the ACL hold.

The router and client files name certificates under /etc/empc/tls and fixed addresses; the tests
load each file with ``zenoh.Config.from_file`` and then point only those paths and addresses at a
throwaway CA made with the ``openssl`` command and at a free loopback port.
"""

from __future__ import annotations

import configparser
import json
import pathlib
import shlex
import shutil
import subprocess
import time

import pytest
import yaml
import zenoh

from services.bus import liveliness_key, liveliness_selector, peer_config
from services.logger.__main__ import main as logger_main
from tests.bus.processes import REPO_ROOT, free_port, wait_for

DEPLOY = REPO_ROOT / "deploy"
ZENOH = DEPLOY / "zenoh"
CONFIG_DIR_ON_HOST = "/etc/empc/zenoh/"
NODES = ("emulator-d1", "runtime-d1", "logger", "synthesis")
#: Seconds to wait for a message that should arrive, and to be sure one that should not does not.
DELIVERY_TIMEOUT_S = 10.0
SETTLE_S = 1.0
QUERY_TIMEOUT_S = 5.0
OPENSSL_TIMEOUT_S = 30


def _config(name: str, **overrides) -> zenoh.Config:
    config = zenoh.Config.from_file(str(ZENOH / name))
    for key, value in overrides.items():
        config.insert_json5(key, json.dumps(value))
    return config


def _get(config: zenoh.Config, key: str):
    return json.loads(config.get_json(key))


def _openssl(*args: str, cwd: pathlib.Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=OPENSSL_TIMEOUT_S)


def _make_ca(folder: pathlib.Path, names: tuple[str, ...], ca_name: str = "ca") -> None:
    """A CA ``<ca_name>.pem`` and, for each name, ``name.pem``/``name-key.pem`` with CN=name."""
    folder.mkdir(parents=True, exist_ok=True)
    curve = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _openssl("req", "-x509", *curve, "-keyout", f"{ca_name}-key.pem", "-out", f"{ca_name}.pem", "-days", "2",
             "-subj", f"/CN=empc-test-{ca_name}", "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=folder)
    for name in names:
        (folder / f"{name}.ext").write_text(
            "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
            f"extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=DNS:localhost,IP:127.0.0.1,DNS:{name}\n"
        )
        _openssl("req", *curve, "-keyout", f"{name}-key.pem", "-out", f"{name}.csr", "-subj", f"/CN={name}",
                 cwd=folder)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca_name}.pem",
                 "-CAkey", f"{ca_name}-key.pem", "-CAcreateserial", "-out", f"{name}.pem", "-days", "2",
                 "-extfile", f"{name}.ext", cwd=folder)


@pytest.fixture(scope="module")
def tls(tmp_path_factory) -> pathlib.Path:
    if shutil.which("openssl") is None:
        pytest.skip("no openssl command to make the throwaway CA (and no `cryptography` package installed)")
    folder = tmp_path_factory.mktemp("tls")
    _make_ca(folder, ("router", *NODES))
    _make_ca(folder / "foreign", ("logger",), ca_name="foreign-ca")
    return folder


def _router(tls: pathlib.Path, port: int) -> zenoh.Session:
    return zenoh.open(_config("router.json5", **{
        "listen/endpoints": [f"tls/127.0.0.1:{port}"],
        "transport/link/tls/root_ca_certificate": str(tls / "ca.pem"),
        "transport/link/tls/listen_certificate": str(tls / "router.pem"),
        "transport/link/tls/listen_private_key": str(tls / "router-key.pem"),
    }))


def _client(node: str, tls: pathlib.Path, port: int, ca: pathlib.Path | None = None) -> zenoh.Session:
    return zenoh.open(_config(f"client-{node}.json5", **{
        "connect/endpoints": [f"tls/localhost:{port}"],
        "transport/link/tls/root_ca_certificate": str(tls / "ca.pem"),
        "transport/link/tls/connect_certificate": str((ca or tls) / f"{node}.pem"),
        "transport/link/tls/connect_private_key": str((ca or tls) / f"{node}-key.pem"),
    }))


def test_every_config_file_loads_with_its_mode_and_without_multicast():
    files = sorted(ZENOH.glob("*.json5"))
    assert {f.name for f in files} == {"peer.json5", "router.json5", *(f"client-{n}.json5" for n in NODES)}
    for path in files:
        config = zenoh.Config.from_file(str(path))
        assert _get(config, "mode") == path.stem.split("-")[0], path.name
        assert _get(config, "scouting/multicast/enabled") is False, path.name
    for node in NODES:
        config = zenoh.Config.from_file(str(ZENOH / f"client-{node}.json5"))
        assert _get(config, "connect/endpoints")[0].startswith("tls/")
        assert _get(config, "transport/link/tls/enable_mtls") is True
        assert _get(config, "transport/link/tls/connect_certificate") == f"/etc/empc/tls/{node}.pem"
    router = zenoh.Config.from_file(str(ZENOH / "router.json5"))
    assert _get(router, "access_control/enabled") is True
    assert _get(router, "access_control/default_permission") == "deny"


def test_the_peer_file_is_the_default_configuration():
    from_file, default = zenoh.Config.from_file(str(ZENOH / "peer.json5")), peer_config()
    for key in ("mode", "listen/endpoints", "listen/exit_on_failure", "connect/endpoints",
                "connect/exit_on_failure", "connect/timeout_ms", "scouting/multicast/enabled",
                "scouting/gossip/enabled"):
        assert _get(from_file, key) == _get(default, key), key


def test_two_sessions_of_the_peer_file_talk():
    port = free_port()
    overrides = {"listen/endpoints": [f"tcp/127.0.0.1:{port}", "tcp/127.0.0.1:0"],
                 "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}
    received = []
    with _open_peer(overrides) as first, _open_peer(overrides) as second:
        first.declare_subscriber("empc/drives/d1/status", lambda s: received.append(s.payload.to_bytes()))
        publisher = second.declare_publisher("empc/drives/d1/status")
        wait_for(lambda: publisher.matching_status.matching, DELIVERY_TIMEOUT_S, "the peers to meet")
        publisher.put(b"hello")
        wait_for(lambda: received == [b"hello"], DELIVERY_TIMEOUT_S, "the message")


def _open_peer(overrides: dict) -> zenoh.Session:
    return zenoh.open(_config("peer.json5", **overrides))


class _Inbox:
    def __init__(self) -> None:
        self.payloads: list[str] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        self.payloads.append(f"{sample.key_expr}={sample.payload.to_string()}")


def test_mutual_tls_and_the_acl_limit_each_node_to_its_own_keys(tls):
    port = free_port()
    router = _router(tls, port)
    sessions = {}
    try:
        for node in NODES:
            sessions[node] = _client(node, tls, port)
        emulator, runtime, logger, synthesis = (sessions[n] for n in NODES)
        heard = {node: _Inbox() for node in ("emulator", "runtime", "logger")}
        logger.declare_subscriber("empc/**", heard["logger"])
        emulator.declare_subscriber("empc/drives/d1/command", heard["emulator"])
        runtime.declare_subscriber("empc/drives/d1/measurement", heard["runtime"])
        synthesis.declare_queryable("empc/artefacts/**", lambda query: query.reply(query.key_expr, b"law"))
        alive = []
        # history: tokens declared before this subscription reached the router are reported too.
        emulator.liveliness().declare_subscriber(
            liveliness_selector("d1"), lambda sample: alive.append(str(sample.key_expr)), history=True
        )
        token = runtime.liveliness().declare_token(liveliness_key("d1", "runtime"))

        expected = {
            "logger": {"empc/drives/d1/measurement=from-emulator", "empc/drives/d1/command=from-runtime"},
            "emulator": {"empc/drives/d1/command=from-runtime"},
            "runtime": {"empc/drives/d1/measurement=from-emulator"},
        }

        def one_round() -> bool:
            emulator.put("empc/drives/d1/measurement", "from-emulator")
            runtime.put("empc/drives/d1/command", "from-runtime")
            # Keys the sender does not own. A session hears its own puts locally, so each forgery
            # is looked for in the other sessions only.
            emulator.put("empc/drives/d1/command", "forged-by-emulator")
            runtime.put("empc/drives/d1/measurement", "forged-by-runtime")
            logger.put("empc/drives/d1/command", "forged-by-logger")
            emulator.put("empc/drives/d2/measurement", "other-drive-by-emulator")
            time.sleep(0.05)
            return all(want <= set(heard[node].payloads) for node, want in expected.items())

        # Rounds until the allowed traffic flows (the routes may take a moment), then one more.
        wait_for(one_round, DELIVERY_TIMEOUT_S, "the allowed messages to arrive")
        one_round()
        time.sleep(SETTLE_S)
        assert [p for p in heard["logger"].payloads if "forged-by-emulator" in p or "forged-by-runtime" in p
                or "other-drive" in p] == []
        assert [p for p in heard["emulator"].payloads if "forged" in p and "emulator" not in p] == []
        assert [p for p in heard["runtime"].payloads if "forged" in p and "runtime" not in p] == []

        wait_for(lambda: "empc/drives/d1/alive/runtime" in alive, DELIVERY_TIMEOUT_S,
                 "the emulator to see the runtime's liveliness token")
        token.undeclare()
        replies = list(runtime.get("empc/artefacts/pmsm-empsc/1", timeout=QUERY_TIMEOUT_S))
        assert [r.ok.payload.to_bytes() for r in replies if r.ok is not None] == [b"law"]
        assert list(emulator.get("empc/artefacts/pmsm-empsc/1", timeout=QUERY_TIMEOUT_S)) == []
    finally:
        for session in sessions.values():
            session.close()
        router.close()


def test_a_client_with_a_foreign_certificate_cannot_connect(tls):
    port = free_port()
    router = _router(tls, port)
    try:
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            _client("logger", tls, port, ca=tls / "foreign")
        _client("logger", tls, port).close()  # the router itself is fine
    finally:
        router.close()


def _exec_start(unit: pathlib.Path) -> list[str]:
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.read(unit)
    return shlex.split(parser["Service"]["ExecStart"].replace("\\\n", " "))


def _zenoh_config_file(command: list[str], instance: str = "d1") -> pathlib.Path:
    flag = "--zenoh-config" if "--zenoh-config" in command else "--config"
    on_host = command[command.index(flag) + 1].replace("%i", instance)
    assert on_host.startswith(CONFIG_DIR_ON_HOST), on_host
    return ZENOH / on_host.removeprefix(CONFIG_DIR_ON_HOST)


def test_systemd_units_name_existing_configs_and_valid_logger_options(tmp_path):
    units = sorted((DEPLOY / "systemd").glob("*.service"))
    assert {u.name for u in units} == {"empc-zenoh-router.service", "empc-emulator@.service",
                                       "empc-runtime@.service", "empc-logger.service"}
    for unit in units:
        command = _exec_start(unit)
        assert _zenoh_config_file(command).is_file(), unit.name
    logger_command = _exec_start(DEPLOY / "systemd" / "empc-logger.service")
    _parses_as_logger(logger_command[logger_command.index("serve"):])
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        return
    # `systemd-analyze verify` checks the syntax, once the programs it names exist on this machine.
    for unit in units:
        text = unit.read_text().replace("/opt/empc/.venv/bin/empc", shutil.which("true"))
        text = text.replace("/usr/bin/zenohd", shutil.which("true"))
        copy = tmp_path / unit.name.replace("@.", "@d1.")
        copy.write_text(text)
        result = subprocess.run([analyze, "verify", str(copy)], capture_output=True, text=True,
                                timeout=OPENSSL_TIMEOUT_S)
        assert [line for line in result.stderr.splitlines() if copy.name in line] == [], result.stderr


def _parses_as_logger(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        logger_main([*argv, "--help"])
    assert stop.value.code == 0
    for option in argv:
        if option.startswith("--"):
            assert option in {"--out", "--rotate-mb", "--rotate-s", "--zenoh-config"}, option


def test_compose_file_wires_the_nodes_to_the_router():
    compose = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    services = compose["services"]
    assert set(services) == {"router", "emulator-d1", "runtime-d1", "logger"}
    assert "router.empc.local" in services["router"]["networks"]["bus"]["aliases"]
    assert _zenoh_config_file(services["router"]["command"]).name == "router.json5"
    for name in ("emulator-d1", "runtime-d1", "logger"):
        command = services[name]["command"]
        assert _zenoh_config_file(command).name == f"client-{name}.json5"
        assert services[name]["depends_on"] == ["router"]
        config = zenoh.Config.from_file(str(_zenoh_config_file(command)))
        assert _get(config, "connect/endpoints") == ["tls/router.empc.local:7448"]
    _parses_as_logger(services["logger"]["command"])
    assert (DEPLOY / "Dockerfile").is_file()
