"""Sequence-number bookkeeping: losses, duplicates and publisher restarts, per topic."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from services.bus.messages import BusMessage, Status


class Arrival(StrEnum):
    """How one message relates to the previous one seen on its topic."""

    FIRST = "first"
    IN_ORDER = "in_order"
    GAP = "gap"  # messages were lost in between
    DUPLICATE = "duplicate"  # seq already seen, or older than the last one (reordered)
    RESTART = "restart"  # seq fell back to 0: the publisher restarted


def sequence_stream(topic: str, message: BusMessage) -> str:
    """The name under which ``message``'s ``seq`` is counted.

    Every channel has one publisher except ``status``, which the runtime and the emulator of a
    drive share: each node numbers its own status messages, so they are counted per node.
    """
    return f"{topic}#{message.node}" if isinstance(message, Status) else topic


@dataclass
class TopicSequence:
    """Counters of one topic."""

    last: int
    received: int = 1
    gaps: int = 0  # number of gap events
    missing: int = 0  # messages lost in those gaps
    duplicates: int = 0
    restarts: int = 0


class SequenceTracker:
    """Counts, per topic, the messages missing between consecutive sequence numbers."""

    def __init__(self) -> None:
        self.topics: dict[str, TopicSequence] = {}

    def observe(self, topic: str, seq: int) -> Arrival:
        """Record one message and say how it arrived."""
        counts = self.topics.get(topic)
        if counts is None:
            self.topics[topic] = TopicSequence(last=seq)
            return Arrival.FIRST
        counts.received += 1
        if seq == counts.last + 1:
            counts.last = seq
            return Arrival.IN_ORDER
        if seq > counts.last:
            counts.gaps += 1
            counts.missing += seq - counts.last - 1
            counts.last = seq
            return Arrival.GAP
        if seq == 0:
            counts.restarts += 1
            counts.last = seq
            return Arrival.RESTART
        counts.duplicates += 1
        return Arrival.DUPLICATE

    @property
    def missing(self) -> int:
        """Messages lost over every topic."""
        return sum(counts.missing for counts in self.topics.values())

    def summary(self) -> dict[str, dict[str, int]]:
        """Per-topic counters as plain data (for status messages and reports)."""
        return {
            topic: {"received": c.received, "gaps": c.gaps, "missing": c.missing,
                    "duplicates": c.duplicates, "restarts": c.restarts}
            for topic, c in sorted(self.topics.items())
        }
