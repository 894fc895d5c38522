"""Recovery of an MCAP file whose writer died (kill -9, power loss) before writing its summary."""

from __future__ import annotations

import os
import pathlib
import struct
import zlib
from dataclasses import dataclass

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from services.logger._mcap_format import McapFile
from services.logger._settings import DEFAULT_CHUNK_BYTES, LIBRARY, PROFILE

#: What a torn record can raise while it is parsed: truncation, bad lengths, bad compressed data.
_TORN = (McapError, EOFError, ValueError, KeyError, MemoryError, struct.error, zlib.error, UnicodeDecodeError)


@dataclass(frozen=True)
class RecoveryReport:
    messages: int
    channels: int
    bytes_read: int
    bytes_dropped: int
    complete: bool  # the input ended with a valid footer: nothing was lost

    def __str__(self) -> str:
        state = "complete file" if self.complete else f"{self.bytes_dropped} trailing bytes dropped"
        return f"{self.messages} messages on {self.channels} channels recovered ({state})"


def recover(broken: str | os.PathLike[str], out: str | os.PathLike[str]) -> RecoveryReport:
    """Copy every record of ``broken`` up to its last complete one into a valid MCAP file ``out``.

    Schemas, channels (without their metadata map, which empc leaves empty), messages and metadata
    records are kept; indexes and statistics are rebuilt.
    """
    broken, out = pathlib.Path(broken), pathlib.Path(out)
    if broken.resolve() == out.resolve():
        raise ValueError("write the recovered file next to the broken one, not over it")
    size = broken.stat().st_size
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    messages = 0
    complete = False
    with broken.open("rb") as source, out.open("wb") as target:
        writer = McapFile(target, DEFAULT_CHUNK_BYTES, PROFILE, f"{LIBRARY} recover")
        records = StreamReader(source, validate_crcs=True).records
        good_offset = 0
        try:
            for record in records:
                if isinstance(record, Schema) and record.id not in schemas:
                    schemas[record.id] = writer.add_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel) and record.id not in channels:
                    channels[record.id] = writer.add_channel(
                        record.topic, record.message_encoding, schemas.get(record.schema_id, 0)
                    )
                elif isinstance(record, Message):
                    writer.add_message(channels[record.channel_id], record.sequence, record.log_time,
                                       record.publish_time, record.data)
                    messages += 1
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, record.metadata)
                good_offset = source.tell()
            complete = True
        except _TORN:
            pass
        writer.finish()
    return RecoveryReport(
        messages=messages, channels=len(channels), bytes_read=size,
        bytes_dropped=0 if complete else size - good_offset, complete=complete,
    )
