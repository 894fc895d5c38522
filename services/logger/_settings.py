"""Every constant of the logger in one place."""

from __future__ import annotations

#: Uncompressed bytes a chunk collects before it is compressed and written. After kill -9 at most
#: one chunk (or ``DEFAULT_FLUSH_S`` of messages, whichever is less) is lost.
DEFAULT_CHUNK_BYTES = 1 << 20
#: Seconds after which a partly filled chunk is written anyway, so a quiet session reaches disk.
DEFAULT_FLUSH_S = 1.0

#: MCAP encodings that Foxglove understands for our JSON messages.
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
#: MCAP header profile: empty, as the file follows no ROS profile.
PROFILE = ""
#: Writer named in the MCAP header.
LIBRARY = "empc"
#: Name of the MCAP metadata record holding the sequence-gap counters of one file.
SEQUENCE_METADATA = "empc.sequence"
#: Name of the MCAP metadata record with the caller's description of the session (first in each file).
SESSION_METADATA = "empc.session"
#: The writer reads its clock (flush and rotation timers) once per this many messages.
CLOCK_EVERY_MESSAGES = 256
#: MCAP's message sequence field is 32 bits wide.
MCAP_SEQUENCE_MODULUS = 1 << 32

#: Rotated files are named ``<stem>-NNNN<suffix>``: sortable, and never the unrotated name.
ROTATED_NAME = "{stem}-{index:04d}{suffix}"

#: Seconds between two progress lines of the logger node, and between two looks at the writer clock.
REPORT_PERIOD_S = 5.0
TICK_S = 0.05

#: A re-run controller's i_q_ref differing from the logged one by more than this (A) is a divergence.
REPLAY_TOLERANCE_A = 1e-9
#: ``replay --publish`` waits this long (s) for a subscriber before it starts the session's clock.
PUBLISH_MATCH_TIMEOUT_S = 5.0
PUBLISH_MATCH_POLL_S = 0.01
