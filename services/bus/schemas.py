"""JSON Schemas of the bus messages, exported from the models into schemas/bus/.

The same text goes into the schema records of MCAP files, so Foxglove and any JSON-Schema tool
see exactly what the models define. Regenerate with ``python -m services.bus``; ``--check``
exits non-zero when the committed files are stale.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from services.bus._settings import SCHEMA_FOLDER, SCHEMA_NAME_PREFIX
from services.bus.keys import Channel
from services.bus.messages import MESSAGE_TYPES, BusMessage

_REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
#: Where the committed schemas live.
DEFAULT_FOLDER = _REPO_ROOT / SCHEMA_FOLDER


def schema_name(model: type[BusMessage]) -> str:
    """Name of the schema of ``model``, e.g. ``empc.bus.Measurement`` (MCAP schema name and ``$id``)."""
    return f"{SCHEMA_NAME_PREFIX}{model.__name__}"


def schema_of(model: type[BusMessage]) -> dict:
    """JSON Schema (draft 2020-12) of the JSON that the codec writes for ``model``."""
    schema = model.model_json_schema(mode="serialization")
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": schema_name(model), **schema}


def schema_text(model: type[BusMessage]) -> str:
    """Canonical text of the schema: the exact content of the committed file."""
    return json.dumps(schema_of(model), indent=2, sort_keys=False) + "\n"


def schema_files() -> dict[str, str]:
    """File name to text, one per channel: ``measurement.json`` and so on."""
    return {f"{channel.value}.json": schema_text(MESSAGE_TYPES[channel]) for channel in Channel}


def write_schemas(folder: pathlib.Path = DEFAULT_FOLDER) -> list[pathlib.Path]:
    """Write every schema into ``folder``; return the paths written."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in schema_files().items():
        path = folder / name
        path.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths


def stale_schemas(folder: pathlib.Path = DEFAULT_FOLDER) -> list[str]:
    """Names of the schema files in ``folder`` that are missing or differ from the models."""
    return [
        name
        for name, text in schema_files().items()
        if not (folder / name).is_file() or (folder / name).read_text(encoding="utf-8") != text
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.bus", description=__doc__)
    parser.add_argument("--check", action="store_true", help="only report stale files, exit 1 if any")
    parser.add_argument("--out", type=pathlib.Path, default=DEFAULT_FOLDER, help="schema folder")
    args = parser.parse_args(argv)
    if args.check:
        stale = stale_schemas(args.out)
        for name in stale:
            print(f"stale: {args.out / name}", file=sys.stderr)
        return 1 if stale else 0
    for path in write_schemas(args.out):
        print(path)
    return 0
