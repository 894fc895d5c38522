"""A bus peer for the tests: publishes measurements, or prints the messages it receives.

    python tests/bus/peer_node.py publish DRIVE COUNT PERIOD_S [SKIP_EVERY]
    python tests/bus/peer_node.py listen DRIVE COUNT TIMEOUT_S
"""

from __future__ import annotations

import sys
import time

from services.bus import Measurement, decode_key, drive_key, drive_selector, encode, open_session

#: Seconds the publisher waits for a subscriber before it starts anyway.
MATCH_TIMEOUT_S = 10.0


def publish(drive: str, count: int, period: float, skip_every: int = 0) -> None:
    """Publish ``count`` measurements; with ``skip_every`` n, every n-th seq is left out (a loss)."""
    with open_session() as session:
        publisher = session.declare_publisher(drive_key(drive, "measurement"))
        deadline = time.monotonic() + MATCH_TIMEOUT_S
        while not publisher.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        for seq in range(count):
            if skip_every and seq % skip_every == skip_every - 1:
                continue
            publisher.put(encode(Measurement(seq=seq, t=seq * period, theta_e=0.0, omega_m=float(seq),
                                             i_dq=(0.0, 1.0))))
            time.sleep(period)


def listen(drive: str, count: int, timeout: float) -> int:
    received = []
    with open_session() as session:
        session.declare_subscriber(
            drive_selector(drive), lambda sample: received.append(decode_key(str(sample.key_expr),
                                                                             sample.payload.to_bytes()))
        )
        print("ready", flush=True)
        deadline = time.monotonic() + timeout
        while len(received) < count and time.monotonic() < deadline:
            time.sleep(0.01)
    for message in received[:count]:
        print(type(message).__name__, message.seq, flush=True)
    return 0 if len(received) >= count else 1


if __name__ == "__main__":
    role, drive, count, value = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    if role == "publish":
        sys.exit(publish(drive, count, value, *map(int, sys.argv[5:])))
    sys.exit(listen(drive, count, value))
