from __future__ import annotations

from services.bus import Arrival, Measurement, SequenceTracker, Status, sequence_stream


def test_losses_duplicates_and_restarts_are_counted_per_topic():
    tracker = SequenceTracker()
    arrivals = [tracker.observe("a", seq) for seq in (0, 1, 2, 5, 5, 3, 6, 0, 1)]
    assert arrivals == [Arrival.FIRST, Arrival.IN_ORDER, Arrival.IN_ORDER, Arrival.GAP, Arrival.DUPLICATE,
                        Arrival.DUPLICATE, Arrival.IN_ORDER, Arrival.RESTART, Arrival.IN_ORDER]
    tracker.observe("b", 10)
    tracker.observe("b", 12)
    assert tracker.summary() == {
        "a": {"received": 9, "gaps": 1, "missing": 2, "duplicates": 2, "restarts": 1},
        "b": {"received": 2, "gaps": 1, "missing": 1, "duplicates": 0, "restarts": 0},
    }
    assert tracker.missing == 3


def test_status_is_counted_per_node_as_two_nodes_share_its_key():
    tracker = SequenceTracker()
    topic = "empc/drives/d1/status"
    for seq in range(3):
        for node in ("runtime", "emulator"):
            message = Status(seq=seq, node=node, state="ok")
            assert tracker.observe(sequence_stream(topic, message), seq) != Arrival.DUPLICATE
    assert tracker.missing == 0 and set(tracker.summary()) == {f"{topic}#runtime", f"{topic}#emulator"}
    measurement = Measurement(seq=0, t=0.0, theta_e=0.0, omega_m=0.0, i_dq=(0.0, 0.0))
    assert sequence_stream("empc/drives/d1/measurement", measurement) == "empc/drives/d1/measurement"
