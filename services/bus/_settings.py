"""Every constant of the bus in one place: key layout, schema version, Zenoh defaults."""

from __future__ import annotations

#: Version of the message schemas; a decoder refuses messages of any other version.
SCHEMA_VERSION = 1

#: First chunk of every empc key expression.
KEY_ROOT = "empc"
#: Selector that matches every message of the system (what the logger records).
ALL_KEYS = f"{KEY_ROOT}/**"

#: Drive ids, artefact names and versions become one chunk of a key expression, so they must not
#: contain Zenoh's special characters (``/ * $ ? #``) and stay short enough to read in a log.
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"

#: Loopback TCP port where peers meet when there is no multicast scouting: the first peer to start
#: listens on it, the others connect to it and then learn each other through gossip.
DEFAULT_PORT = 7457
#: Loopback address of the default peer configuration.
LOOPBACK = "127.0.0.1"
#: Environment variables that override the defaults (the command-line options override them in turn).
ENV_CONFIG = "EMPC_ZENOH_CONFIG"
ENV_PORT = "EMPC_ZENOH_PORT"
#: Worker threads of Zenoh's receiving runtime in the loop's nodes (emulator, runtime): one message
#: of the loop then wakes one receiving thread, not two (services.bus.session.receive_threads).
LOOP_RX_THREADS = 1
#: Zenoh's own environment variable for the sizes of its runtimes (services.bus.session.receive_threads).
ENV_ZENOH_RUNTIME = "ZENOH_RUNTIME"

#: Folder of the exported JSON Schemas, relative to the repository root.
SCHEMA_FOLDER = "schemas/bus"
#: Prefix of the schema names in MCAP files and of the JSON Schema ``$id``.
SCHEMA_NAME_PREFIX = "empc.bus."
#: What services.bus.session.low_latency() sets in a Zenoh configuration.
LOW_LATENCY_SETTINGS = {"transport/unicast/lowlatency": True, "transport/unicast/qos/enabled": False}
