"""The bus shared by the Zenoh nodes: key expressions, messages, the one codec, Zenoh sessions.

Quick reference::

    from services.bus import Measurement, drive_key, encode, decode_key, open_session

    session = open_session()                      # loopback peer, no router needed
    pub = session.declare_publisher(drive_key("d1", "measurement"))
    pub.put(encode(Measurement(seq=0, t=0.0, theta_e=0.0, omega_m=0.0, i_dq=(0.0, 0.0))))
"""

from services.bus._settings import ALL_KEYS, DEFAULT_PORT, LOOP_RX_THREADS, SCHEMA_VERSION
from services.bus.codec import DecodeError, decode, decode_key, encode, model_for, model_for_key
from services.bus.keys import (
    ArtefactKey,
    Channel,
    DriveKey,
    InvalidKey,
    artefact_key,
    artefact_selector,
    drive_key,
    drive_selector,
    liveliness_key,
    liveliness_selector,
    parse_key,
    validate_name,
)
from services.bus.messages import MESSAGE_TYPES, BusMessage, Command, Measurement, Status, Truth
from services.bus.schemas import schema_name, schema_text, stale_schemas, write_schemas
from services.bus.sequence import Arrival, SequenceTracker, sequence_stream
from services.bus.session import (
    add_zenoh_arguments,
    config_from_args,
    declare_loop_publisher,
    load_config,
    loop_callback,
    open_session,
    peer_config,
    receive_threads,
    resolve_config,
)

__all__ = [
    "ALL_KEYS", "DEFAULT_PORT", "LOOP_RX_THREADS", "SCHEMA_VERSION",
    "DecodeError", "decode", "decode_key", "encode", "model_for", "model_for_key",
    "ArtefactKey", "Channel", "DriveKey", "InvalidKey", "artefact_key", "artefact_selector", "drive_key",
    "drive_selector", "liveliness_key", "liveliness_selector", "parse_key", "validate_name",
    "MESSAGE_TYPES", "BusMessage", "Command", "Measurement", "Status", "Truth",
    "schema_name", "schema_text", "stale_schemas", "write_schemas",
    "Arrival", "SequenceTracker", "sequence_stream",
    "add_zenoh_arguments", "config_from_args", "declare_loop_publisher", "load_config", "loop_callback",
    "open_session", "peer_config",
    "receive_threads", "resolve_config",
]
