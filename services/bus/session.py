"""Zenoh configuration and sessions for the empc nodes.

The default is peer-to-peer on loopback with multicast scouting off, so one machine needs no
router: every peer listens on an ephemeral loopback port and also tries to listen on the
rendezvous port (``DEFAULT_PORT``); the first peer up gets it. Every peer connects to the
rendezvous port, retrying, and gossip scouting tells the peers of each other, so they form a full
mesh that outlives the peer holding the rendezvous port.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib

import zenoh

from services.bus._settings import (
    DEFAULT_PORT,
    ENV_CONFIG,
    ENV_PORT,
    ENV_ZENOH_RUNTIME,
    LOOPBACK,
    LOW_LATENCY_SETTINGS,
)


def peer_config(port: int = DEFAULT_PORT, host: str = LOOPBACK) -> zenoh.Config:
    """The default configuration: a peer on ``host`` meeting the others at ``host:port``."""
    rendezvous = f"tcp/{host}:{port}"
    config = zenoh.Config()
    settings = {
        "mode": "peer",
        "listen/endpoints": [rendezvous, f"tcp/{host}:0"],
        # Losing the race for the rendezvous port is the normal case for every peer but the first.
        "listen/exit_on_failure": False,
        "connect/endpoints": [rendezvous],
        "connect/exit_on_failure": False,
        # Do not wait for the rendezvous at open: the node may be the first one up.
        "connect/timeout_ms": 0,
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": True,
    }
    for key, value in settings.items():
        config.insert_json5(key, json.dumps(value))
    return config


def load_config(path: str | os.PathLike[str]) -> zenoh.Config:
    """A configuration from a JSON5 file such as those in deploy/zenoh/."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Zenoh configuration {path} does not exist")
    return zenoh.Config.from_file(str(path))


def resolve_config(
    config_path: str | os.PathLike[str] | None = None, port: int | None = None
) -> zenoh.Config:
    """The configuration a node uses.

    A file (``config_path``, else ``$EMPC_ZENOH_CONFIG``) wins; otherwise the default peer
    configuration on ``port``, else ``$EMPC_ZENOH_PORT``, else ``DEFAULT_PORT``.
    """
    config_path = config_path or os.environ.get(ENV_CONFIG)
    if config_path:
        return load_config(config_path)
    if port is None:
        port = int(os.environ.get(ENV_PORT, DEFAULT_PORT))
    return peer_config(port)


def open_session(config: zenoh.Config | None = None) -> zenoh.Session:
    """Open a Zenoh session with ``config``, or with :func:`resolve_config`'s choice when None."""
    return zenoh.open(config if config is not None else resolve_config())


def declare_loop_publisher(session: zenoh.Session, key: str, express: bool = False) -> zenoh.Publisher:
    """A publisher of the control loop (measurements, commands): congestion control blocks rather than
    drops a sample, at real-time priority; ``express`` sends each sample without batching."""
    return session.declare_publisher(key, express=express, congestion_control=zenoh.CongestionControl.BLOCK,
                                     priority=zenoh.Priority.REAL_TIME)


def loop_callback(callback, handler: str) -> zenoh.handlers.Callback:
    """The control loop's subscriber handler: ``handler`` "direct" runs ``callback`` on Zenoh's receiving
    thread, without the hand-off to zenoh-python's callback thread; anything else hands it off."""
    return zenoh.handlers.Callback(callback, indirect=handler != "direct")


def add_zenoh_arguments(parser: argparse.ArgumentParser, rx_threads: int | None = None) -> None:
    """Add ``--zenoh-config``, ``--zenoh-port``, ``--zenoh-low-latency`` and ``--zenoh-rx-threads``.

    ``rx_threads`` is the default of the last one (None: Zenoh's own); see :func:`receive_threads`.
    """
    group = parser.add_argument_group("Zenoh")
    group.add_argument(
        "--zenoh-config", metavar="FILE", default=None,
        help=f"JSON5 configuration file (default: ${ENV_CONFIG}, else a loopback peer)",
    )
    group.add_argument(
        "--zenoh-port", metavar="PORT", type=int, default=None,
        help=f"rendezvous port of the loopback peers (default: ${ENV_PORT}, else {DEFAULT_PORT})",
    )
    group.add_argument(
        "--zenoh-low-latency", action="store_true",
        help="Zenoh's low-latency transport (no transmission queue, no QoS; see low_latency())",
    )
    group.add_argument(
        "--zenoh-rx-threads", metavar="N", type=int, default=rx_threads,
        help=f"worker threads of Zenoh's receiving runtime (default: {rx_threads or 'Zenoh’s'}; "
        f"${ENV_ZENOH_RUNTIME} wins; see receive_threads())",
    )


def receive_threads(count: int) -> bool:
    """Give Zenoh's receiving runtime ``count`` worker threads; False when ``$ZENOH_RUNTIME`` is set.

    Zenoh reads its runtime configuration from the environment when it starts its runtimes, so this
    must come before the first session is opened. With Zenoh's default of two, a message of the loop
    wakes one receiving thread and then the other; with one, the second wake-up goes (README, issue 5).
    A setting the user made in the environment is left alone.
    """
    if ENV_ZENOH_RUNTIME in os.environ:
        return False
    os.environ[ENV_ZENOH_RUNTIME] = f"(rx: (worker_threads: {count}))"
    return True


def low_latency(config: zenoh.Config) -> zenoh.Config:
    """``config`` with Zenoh's low-latency unicast transport, which needs QoS off.

    A put is then written to the link by the calling thread, instead of being queued for the
    transmission thread (one thread hand-off less per message; no batching, no priorities). Peers with
    and without it connect to each other. The transport does not fragment: a message larger than one
    batch (64 KiB) is dropped, so a node fetching artefacts over Zenoh must not use it.
    """
    for key, value in LOW_LATENCY_SETTINGS.items():
        config.insert_json5(key, json.dumps(value))
    return config


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """The configuration chosen by the options of :func:`add_zenoh_arguments` (rx threads included)."""
    if getattr(args, "zenoh_rx_threads", None):
        receive_threads(args.zenoh_rx_threads)
    config = resolve_config(args.zenoh_config, args.zenoh_port)
    return low_latency(config) if args.zenoh_low_latency else config
