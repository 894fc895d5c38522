"""The one codec of the bus: a message model to JSON bytes and back.

Used alike by the runtime, the emulator, the logger, offline simulation and replay, so a file
written offline and a live session hold the same bytes. pydantic's compiled serializer and
parser are used directly: they are several times faster than ``json`` over dicts
(tests/benchmarks/bench_logger.py).
"""

from __future__ import annotations

import functools
from typing import TypeVar

from pydantic import ValidationError

from services.bus.keys import ArtefactKey, Channel, parse_key
from services.bus.messages import MESSAGE_TYPES, BusMessage

M = TypeVar("M", bound=BusMessage)


class DecodeError(ValueError):
    """Bytes that are not a valid message of the expected channel."""


def encode(message: BusMessage) -> bytes:
    """JSON bytes of ``message`` (UTF-8, no whitespace)."""
    return message.__pydantic_serializer__.to_json(message)


def decode(data: bytes | bytearray | memoryview | str, model: type[M]) -> M:
    """Parse and validate ``data`` as a ``model``; raise :class:`DecodeError` when it is not one."""
    try:
        return model.model_validate_json(data)
    except ValidationError as error:
        raise DecodeError(f"not a valid {model.__name__} message: {error}") from None


def model_for(channel: Channel | str) -> type[BusMessage]:
    """The message model carried by ``channel``."""
    return MESSAGE_TYPES[Channel(channel)]


#: Distinct keys remembered by :func:`model_for_key`: a few per drive.
_KEY_CACHE_SIZE = 4096


@functools.lru_cache(maxsize=_KEY_CACHE_SIZE)
def model_for_key(key: str) -> type[BusMessage]:
    """The message model published on the concrete key expression ``key`` (parsed once per key)."""
    parsed = parse_key(key)
    if isinstance(parsed, ArtefactKey):
        raise DecodeError(f"{key!r} serves artefact files, not bus messages")
    return MESSAGE_TYPES[parsed.channel]


def decode_key(key: str, data: bytes | bytearray | memoryview | str) -> BusMessage:
    """Decode a payload received on ``key``, choosing the model from the key's channel."""
    return decode(data, model_for_key(key))
