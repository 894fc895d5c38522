from __future__ import annotations

from services.bus import Arrival, SequenceTracker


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
