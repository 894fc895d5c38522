"""Zenoh key expressions of the bus (shared/DESIGN.md, "Bus and logs").

``empc/drives/<drive>/<channel>`` carries the control loop of one drive,
``empc/drives/<drive>/alive/<node>`` holds the liveliness tokens of its nodes, and
``empc/artefacts/<name>/<version>`` serves controller artefacts.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum

from services.bus._settings import KEY_ROOT, NAME_PATTERN

_NAME = re.compile(NAME_PATTERN)


class Channel(StrEnum):
    """The four per-drive channels."""

    MEASUREMENT = "measurement"
    COMMAND = "command"
    STATUS = "status"
    TRUTH = "truth"


class InvalidKey(ValueError):
    """A drive id, artefact name or key expression that does not follow the bus layout."""


@dataclass(frozen=True)
class DriveKey:
    drive: str
    channel: Channel

    def __str__(self) -> str:
        return drive_key(self.drive, self.channel)


@dataclass(frozen=True)
class ArtefactKey:
    name: str
    version: str

    def __str__(self) -> str:
        return artefact_key(self.name, self.version)


def validate_name(value: str, what: str = "drive id") -> str:
    """Return ``value`` if it can stand as one chunk of a key expression, else raise :class:`InvalidKey`."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise InvalidKey(
            f"invalid {what} {value!r}: use 1 to 64 letters, digits, '_', '-' or '.', starting with a "
            "letter or digit"
        )
    return value


def drive_key(drive: str, channel: Channel | str) -> str:
    """Key expression of one channel of one drive, e.g. ``empc/drives/d1/measurement``."""
    try:
        channel = Channel(channel)
    except ValueError:
        raise InvalidKey(f"unknown channel {channel!r}: one of {[c.value for c in Channel]}") from None
    return f"{KEY_ROOT}/drives/{validate_name(drive)}/{channel.value}"


def drive_selector(drive: str) -> str:
    """Selector matching every channel of one drive."""
    return f"{KEY_ROOT}/drives/{validate_name(drive)}/*"


def liveliness_key(drive: str, node: str = "runtime") -> str:
    """Key of the liveliness token a node declares for a drive, e.g. ``empc/drives/d1/alive/runtime``.

    The emulator watches it: when the runtime's token goes, the drive goes to its safe state.
    """
    return f"{KEY_ROOT}/drives/{validate_name(drive)}/alive/{validate_name(node, 'node name')}"


def liveliness_selector(drive: str) -> str:
    """Selector matching the liveliness tokens of every node of one drive."""
    return f"{KEY_ROOT}/drives/{validate_name(drive)}/alive/*"


def artefact_key(name: str, version: str) -> str:
    """Key expression where the artefact ``name@version`` is served."""
    return f"{KEY_ROOT}/artefacts/{validate_name(name, 'artefact name')}/{validate_name(version, 'version')}"


def artefact_selector(name: str) -> str:
    """Selector matching every version of one artefact."""
    return f"{KEY_ROOT}/artefacts/{validate_name(name, 'artefact name')}/*"


def parse_key(key: str) -> DriveKey | ArtefactKey:
    """Split a concrete key expression into its parts; raise :class:`InvalidKey` if it is not ours."""
    parts = str(key).split("/")
    if len(parts) == 4 and parts[0] == KEY_ROOT:
        if parts[1] == "drives" and parts[3] in Channel._value2member_map_:
            return DriveKey(validate_name(parts[2]), Channel(parts[3]))
        if parts[1] == "artefacts":
            return ArtefactKey(validate_name(parts[2], "artefact name"), validate_name(parts[3], "version"))
    raise InvalidKey(f"{key!r} is not an empc key expression")
