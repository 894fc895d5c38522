from __future__ import annotations

import json

import pytest

from services.bus import MESSAGE_TYPES, Channel, encode, stale_schemas, write_schemas
from services.bus.schemas import DEFAULT_FOLDER, main
from tests.bus.test_bus_codec import EXAMPLES


def test_committed_schemas_match_the_models(tmp_path):
    written = write_schemas(tmp_path)
    assert sorted(p.name for p in written) == sorted(f"{c.value}.json" for c in Channel)
    for path in written:
        committed = DEFAULT_FOLDER / path.name
        assert committed.is_file(), f"{committed} missing: run python -m services.bus"
        assert committed.read_text() == path.read_text(), (
            f"{committed} is stale: run python -m services.bus"
        )
    assert stale_schemas() == []


def test_check_mode_reports_a_stale_file(tmp_path, capsys):
    write_schemas(tmp_path)
    assert main(["--check", "--out", str(tmp_path)]) == 0
    (tmp_path / "status.json").write_text("{}")
    assert main(["--check", "--out", str(tmp_path)]) == 1
    assert "status.json" in capsys.readouterr().err


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
def test_schema_names_exactly_the_fields_on_the_wire(message):
    channel = next(c for c, model in MESSAGE_TYPES.items() if model is type(message))
    schema = json.loads((DEFAULT_FOLDER / f"{channel.value}.json").read_text())
    fields = json.loads(encode(message))
    assert schema["additionalProperties"] is False
    assert set(schema["properties"]) == set(fields) == set(schema["required"])
