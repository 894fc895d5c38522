"""Reading MCAP session files back into bus messages."""

from __future__ import annotations

import json
import os
import pathlib
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from mcap.exceptions import McapError
from mcap.reader import make_reader

from services.bus import BusMessage, SequenceTracker, decode_key, sequence_stream
from services.logger._settings import SEQUENCE_METADATA, SESSION_METADATA


@dataclass(frozen=True)
class LoggedMessage:
    """One recorded message: where, when it was recorded (``log_time``, ns) and what."""

    topic: str
    log_time: int
    message: BusMessage


class McapSessionReader:
    """Reads one session, possibly rotated over several files (given in order)."""

    def __init__(self, paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> None:
        if isinstance(paths, str | os.PathLike):
            paths = [paths]
        self.paths = [pathlib.Path(p) for p in paths]
        missing = [str(p) for p in self.paths if not p.is_file()]
        if not self.paths or missing:
            raise FileNotFoundError(f"no MCAP session at {missing or 'an empty list'}")

    def records(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, log_time, bytes)`` of every message as recorded, file by file in log-time order."""
        topics = None if topics is None else list(topics)
        for path in self.paths:
            with path.open("rb") as stream:
                for _, channel, record in make_reader(stream).iter_messages(topics=topics):
                    yield channel.topic, record.log_time, record.data

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[LoggedMessage]:
        """Every message, decoded with the bus codec."""
        for topic, log_time, data in self.records(topics):
            yield LoggedMessage(topic, log_time, decode_key(topic, data))

    def topics(self) -> list[str]:
        """The topics of the session, sorted."""
        return sorted(self.topic_counts())

    def topic_counts(self) -> dict[str, int]:
        """Messages per topic over all files, from the files' statistics."""
        counts: Counter[str] = Counter()
        for path in self.paths:
            with path.open("rb") as stream:
                try:
                    summary = make_reader(stream).get_summary()
                except (McapError, struct.error):
                    summary = None
                if summary is None or summary.statistics is None:
                    raise ValueError(f"{path} has no summary: its writer did not finish it "
                                     "(empc mcap recover can rescue its complete chunks)")
                for channel_id, count in summary.statistics.channel_message_counts.items():
                    counts[summary.channels[channel_id].topic] += count
        return dict(counts)

    def session_metadata(self) -> dict[str, str]:
        """The ``metadata`` the writer was given (``McapSessionWriter(metadata=...)``), {} if none."""
        with self.paths[0].open("rb") as stream:
            for metadata in make_reader(stream).iter_metadata():
                if metadata.name == SESSION_METADATA:
                    return dict(metadata.metadata)
        return {}

    def recorded_gaps(self) -> dict[str, dict[str, int]]:
        """The sequence counters the writer stored, summed over the files, per topic."""
        totals: dict[str, Counter[str]] = {}
        for path in self.paths:
            with path.open("rb") as stream:
                for metadata in make_reader(stream).iter_metadata():
                    if metadata.name == SEQUENCE_METADATA:
                        for topic, counters in metadata.metadata.items():
                            totals.setdefault(topic, Counter()).update(json.loads(counters))
        return {topic: dict(counters) for topic, counters in sorted(totals.items())}

    def sequence_gaps(self) -> dict[str, dict[str, int]]:
        """Sequence counters recomputed from the messages themselves (works on recovered files too)."""
        tracker = SequenceTracker()
        for logged in self.messages():
            tracker.observe(sequence_stream(logged.topic, logged.message), logged.message.seq)
        return tracker.summary()
