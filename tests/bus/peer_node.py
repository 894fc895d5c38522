"""A bus peer for the tests: publishes measurements, or prints the messages it receives.

    python tests/bus/peer_node.py publish DRIVE COUNT PERIOD_S
    python tests/bus/peer_node.py listen DRIVE COUNT TIMEOUT_S
"""

from __future__ import annotations

import sys
import time

from services.bus import Measurement, decode_key, drive_key, drive_selector, encode, open_session


def publish(drive: str, count: int, period: float) -> None:
    with open_session() as session:
        publisher = session.declare_publisher(drive_key(drive, "measurement"))
        for seq in range(count):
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
    sys.exit(publish(drive, count, value) if role == "publish" else listen(drive, count, value))
