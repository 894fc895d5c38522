"""A lean MCAP writer (https://mcap.dev/spec) for the logger's hot path.

The ``mcap`` package's writer spends about 9 µs of Python per message, which alone would cap the
logger near the 50 000 messages/s target; here a message costs one ``struct.pack`` into the chunk
buffer. The files are read back with the ``mcap`` package, which checks them (tests/logger).
Schemas and channels are written between chunks, before the first chunk that uses them, so a
stream reader of a truncated file knows every channel of the complete chunks.
"""

from __future__ import annotations

import struct
import zlib
from typing import Protocol

import zstandard

MAGIC = b"\x89MCAP0\r\n"
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX, CHUNK_INDEX = range(1, 9)
STATISTICS, METADATA, METADATA_INDEX, SUMMARY_OFFSET, DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
COMPRESSION = "zstd"

_RECORD = struct.Struct("<BQ")
# Message record: opcode, length, channel_id, sequence, log_time, publish_time (then the data).
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE.size - _RECORD.size


class _Output(Protocol):
    def write(self, data: bytes) -> int: ...
    def tell(self) -> int: ...


def _string(text: str) -> bytes:
    data = text.encode()
    return struct.pack("<I", len(data)) + data


def _string_map(items: dict[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in items.items())
    return struct.pack("<I", len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD.pack(opcode, len(body)) + body


class McapFile:
    """One MCAP file being written: chunked, zstd-compressed, indexed, with statistics."""

    def __init__(self, output: _Output, chunk_bytes: int, profile: str, library: str) -> None:
        self._out = output
        self._chunk_bytes = chunk_bytes
        self._compressor = zstandard.ZstdCompressor()
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = self._end_time = 0
        self._reset_chunk()
        self._out.write(MAGIC + _record(HEADER, _string(profile) + _string(library)))

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        record = _record(SCHEMA, struct.pack("<H", schema_id) + _string(name) + _string(encoding)
                         + struct.pack("<I", len(data)) + data)
        self._schemas.append(record)
        self._out.write(record)
        return schema_id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel_id = len(self._channels) + 1
        record = _record(CHANNEL, struct.pack("<HH", channel_id, schema_id) + _string(topic)
                         + _string(message_encoding) + _string_map({}))
        self._channels.append(record)
        self._channel_counts[channel_id] = 0
        self._out.write(record)
        return channel_id

    def add_message(
        self, channel_id: int, sequence: int, log_time: int, publish_time: int, data: bytes
    ) -> bool:
        """Add one message to the chunk; return True when this wrote a finished chunk to the output."""
        chunk = self._chunk
        offsets = self._index.get(channel_id)
        if offsets is None:
            offsets = self._index[channel_id] = []
        offsets.append(log_time)
        offsets.append(len(chunk))
        chunk += _MESSAGE.pack(
            MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time, publish_time
        )
        chunk += data
        if self._chunk_messages:
            self._chunk_start = min(self._chunk_start, log_time)
            self._chunk_end = max(self._chunk_end, log_time)
        else:
            self._chunk_start = self._chunk_end = log_time
        self._chunk_messages += 1
        self._channel_counts[channel_id] += 1
        if len(chunk) >= self._chunk_bytes:
            self.flush_chunk()
            return True
        return False

    def add_metadata(self, name: str, items: dict[str, str]) -> None:
        self.flush_chunk()
        offset = self._out.tell()
        record = _record(METADATA, _string(name) + _string_map(items))
        self._out.write(record)
        index = struct.pack("<QQ", offset, len(record)) + _string(name)
        self._metadata_indexes.append(_record(METADATA_INDEX, index))

    def flush_chunk(self) -> None:
        """Compress and write the chunk being built, with its message indexes (nothing if empty)."""
        if not self._chunk_messages:
            return
        raw = bytes(self._chunk)
        compressed = self._compressor.compress(raw)
        start = self._out.tell()
        head = struct.pack("<QQQI", self._chunk_start, self._chunk_end, len(raw), zlib.crc32(raw))
        chunk = _record(CHUNK, head + _string(COMPRESSION) + struct.pack("<Q", len(compressed)) + compressed)
        index_start = start + len(chunk)
        indexes, offsets = [], []
        for channel_id, pairs in self._index.items():
            offsets.append(struct.pack("<HQ", channel_id, index_start + sum(map(len, indexes))))
            entries = struct.pack(f"<{len(pairs)}Q", *pairs)
            indexes.append(_record(MESSAGE_INDEX, struct.pack("<HI", channel_id, len(entries)) + entries))
        index_bytes = b"".join(indexes)
        self._out.write(chunk + index_bytes)
        offset_map = b"".join(offsets)
        self._chunk_indexes.append(_record(
            CHUNK_INDEX,
            struct.pack("<QQQQI", self._chunk_start, self._chunk_end, start, len(chunk), len(offset_map))
            + offset_map + struct.pack("<Q", len(index_bytes)) + _string(COMPRESSION)
            + struct.pack("<QQ", len(compressed), len(raw)),
        ))
        if self._message_count:
            self._start_time = min(self._start_time, self._chunk_start)
            self._end_time = max(self._end_time, self._chunk_end)
        else:
            self._start_time, self._end_time = self._chunk_start, self._chunk_end
        self._message_count += self._chunk_messages
        self._reset_chunk()

    def finish(self) -> None:
        """Write the last chunk, the summary section (so readers can seek) and the footer."""
        self.flush_chunk()
        self._out.write(_record(DATA_END, struct.pack("<I", 0)))
        summary_start = self._out.tell()
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in self._channel_counts.items())
        statistics = _record(STATISTICS, struct.pack(
            "<QHIIIIQQI", self._message_count, len(self._schemas), len(self._channels), 0,
            len(self._metadata_indexes), len(self._chunk_indexes), self._start_time, self._end_time,
            len(counts),
        ) + counts)
        groups = [(SCHEMA, self._schemas), (CHANNEL, self._channels), (STATISTICS, [statistics]),
                  (CHUNK_INDEX, self._chunk_indexes), (METADATA_INDEX, self._metadata_indexes)]
        summary, summary_offsets = bytearray(), bytearray()
        for opcode, records in groups:
            if records:
                group = b"".join(records)
                where = struct.pack("<BQQ", opcode, summary_start + len(summary), len(group))
                summary_offsets += _record(SUMMARY_OFFSET, where)
                summary += group
        summary_offset_start = summary_start + len(summary)
        summary += summary_offsets
        footer = _RECORD.pack(FOOTER, 20) + struct.pack("<QQ", summary_start, summary_offset_start)
        crc = zlib.crc32(bytes(summary) + footer)
        self._out.write(bytes(summary) + footer + struct.pack("<I", crc) + MAGIC)

    def _reset_chunk(self) -> None:
        self._chunk = bytearray()
        self._index: dict[int, list[int]] = {}
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
