"""MCAP session files: one channel per bus topic, JSON messages under JSON-Schema schemas.

Live sessions (the logger node) and offline simulation write through the same class, so their
files are the same. Chunks are zstd-compressed and go to the operating system as soon as they are
complete, so after kill -9 everything up to the last complete chunk can be recovered
(:func:`services.logger.recover.recover`).
"""

from __future__ import annotations

import json
import os
import pathlib
import time
from collections.abc import Callable
from types import TracebackType

from services.bus import (
    Arrival,
    BusMessage,
    SequenceTracker,
    decode_key,
    encode,
    schema_name,
    schema_text,
    sequence_stream,
)
from services.logger._mcap_format import McapFile
from services.logger._settings import (
    CLOCK_EVERY_MESSAGES,
    DEFAULT_CHUNK_BYTES,
    DEFAULT_FLUSH_S,
    LIBRARY,
    MCAP_SEQUENCE_MODULUS,
    MESSAGE_ENCODING,
    PROFILE,
    ROTATED_NAME,
    SCHEMA_ENCODING,
    SEQUENCE_METADATA,
    SESSION_METADATA,
)


class _UnbufferedFile:
    """A write-only file without a user-space buffer.

    The MCAP file is written once per finished chunk; passing each write straight to the kernel
    means a killed process loses no complete chunk.
    """

    def __init__(self, path: pathlib.Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._offset = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._offset += len(data)
        return len(data)

    def tell(self) -> int:
        return self._offset

    def flush(self) -> None:
        """Nothing is buffered here."""

    def close(self) -> None:
        os.close(self._fd)


class McapSessionWriter:
    """Writes bus messages to MCAP, rotating files by size or age, counting sequence gaps per topic.

    Parameters
    ----------
    path:
        The file. With rotation, files are ``<stem>-0000.mcap``, ``<stem>-0001.mcap``, ... instead.
    rotate_bytes, rotate_s:
        Start a new file once the current one holds this many bytes (checked as each chunk is
        written, so a file may pass it by one compressed chunk), or is this many seconds old.
    chunk_bytes:
        Uncompressed size of a chunk.
    flush_s:
        A partly filled chunk older than this is written; the clock is read every
        ``CLOCK_EVERY_MESSAGES`` messages and at each :meth:`tick`.
    metadata:
        Written as the MCAP metadata record ``empc.session`` at the start of every file.
    clock:
        Seconds of a monotonic clock, for the flush and rotation timers.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        rotate_bytes: int | None = None,
        rotate_s: float | None = None,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        flush_s: float = DEFAULT_FLUSH_S,
        metadata: dict[str, str] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        for name, value in (("rotate_bytes", rotate_bytes), ("rotate_s", rotate_s), ("flush_s", flush_s)):
            if value is not None and value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        self.path = pathlib.Path(path)
        self.rotate_bytes = rotate_bytes
        self.rotate_s = rotate_s
        self.chunk_bytes = chunk_bytes
        self.flush_s = flush_s
        self.metadata = dict(metadata or {})
        self._clock = clock
        self.sequences = SequenceTracker()
        #: Every file written so far, in order.
        self.paths: list[pathlib.Path] = []
        self.message_count = 0
        self.invalid_count = 0
        self._file: _UnbufferedFile | None = None
        self._mcap: McapFile | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[type[BusMessage], int] = {}
        self._counts_at_open: dict[str, dict[str, int]] = {}
        self._opened_at = 0.0
        self._flushed_at = 0.0
        self._pending = 0  # messages in the chunk being built
        self._file_messages = 0
        self._open_next()

    @property
    def rotating(self) -> bool:
        return self.rotate_bytes is not None or self.rotate_s is not None

    def write(self, topic: str, message: BusMessage, log_time: int | None = None) -> Arrival:
        """Record ``message`` on ``topic`` (a concrete bus key); say how its ``seq`` arrived."""
        return self._add(topic, message, encode(message), log_time)

    def write_received(self, topic: str, data: bytes, log_time: int | None = None) -> Arrival | None:
        """Record bytes received from the bus verbatim after decoding them with the bus codec.

        Returns None, and records nothing, when ``data`` is not a valid message of ``topic``.
        """
        try:
            message = decode_key(topic, data)
        except ValueError:
            self.invalid_count += 1
            return None
        return self._add(topic, message, bytes(data), log_time)

    def tick(self) -> None:
        """Apply the clocks (chunk flush, time rotation) when no message has arrived for a while."""
        now = self._clock()
        if self.rotate_s is not None and now - self._opened_at >= self.rotate_s and self._file_messages:
            self._rotate()
        elif now - self._flushed_at >= self.flush_s:
            self._flush()

    def close(self) -> None:
        """Finish the current file: summary, indexes and the sequence counters as metadata."""
        if self._mcap is None:
            return
        self._finish_file()
        self._mcap = None
        if self._file_messages == 0 and len(self.paths) > 1:
            # Time rotation opened a file that nothing came to.
            self.paths.pop().unlink()

    def __enter__(self) -> McapSessionWriter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()

    def _add(self, topic: str, message: BusMessage, data: bytes, log_time: int | None) -> Arrival:
        if self._mcap is None:
            raise ValueError("the writer is closed")
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._register(topic, type(message))
        arrival = self.sequences.observe(sequence_stream(topic, message), message.seq)
        chunk_written = self._mcap.add_message(
            channel, message.seq % MCAP_SEQUENCE_MODULUS, time.time_ns() if log_time is None else log_time,
            message.stamp, data,
        )
        self.message_count += 1
        self._file_messages += 1
        self._pending += 1
        if chunk_written:
            self._after_chunk()
        elif self.message_count % CLOCK_EVERY_MESSAGES == 0:
            # Reading the clock per message would cost more than the rest of the write.
            self.tick()
        return arrival

    def _register(self, topic: str, model: type[BusMessage]) -> int:
        schema = self._schemas.get(model)
        if schema is None:
            schema = self._mcap.add_schema(schema_name(model), SCHEMA_ENCODING, schema_text(model).encode())
            self._schemas[model] = schema
        channel = self._mcap.add_channel(topic, MESSAGE_ENCODING, schema)
        self._channels[topic] = channel
        return channel

    def _after_chunk(self) -> None:
        self._pending = 0
        self._flushed_at = self._clock()
        if self.rotate_bytes is not None and self._file.tell() >= self.rotate_bytes:
            self._rotate()

    def _flush(self) -> None:
        if self._pending:
            self._mcap.flush_chunk()
        self._after_chunk()

    def _rotate(self) -> None:
        self._finish_file()
        self._open_next()

    def _open_next(self) -> None:
        if self.rotating:
            name = ROTATED_NAME.format(stem=self.path.stem, index=len(self.paths), suffix=self.path.suffix)
            path = self.path.with_name(name)
        else:
            path = self.path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _UnbufferedFile(path)
        self._mcap = McapFile(self._file, self.chunk_bytes, PROFILE, LIBRARY)
        if self.metadata:
            self._mcap.add_metadata(SESSION_METADATA, self.metadata)
        self.paths.append(path)
        self._channels = {}
        self._schemas = {}
        self._counts_at_open = self.sequences.summary()
        self._opened_at = self._flushed_at = self._clock()
        self._pending = 0
        self._file_messages = 0

    def _finish_file(self) -> None:
        # Each file holds the counts of its own messages, so the files of a session add up.
        counters = {}
        for topic, counts in self.sequences.summary().items():
            before = self._counts_at_open.get(topic, {})
            own = {name: value - before.get(name, 0) for name, value in counts.items()}
            counters[topic] = json.dumps(own)
        self._mcap.add_metadata(SEQUENCE_METADATA, counters)
        self._mcap.finish()
        self._file.close()
