"""The exported JSON Schemas stay in sync with the models, and real artefact files satisfy them."""

from __future__ import annotations

import json

import jsonschema_rs  # ships with schemathesis, a test dependency

from services.synthesis import schemas
from services.synthesis.kinds import registry
from services.synthesis.pipeline import compile_artefact

from .test_api import TINY


def test_exported_schemas_match_the_models():
    stale = [
        relative
        for relative, schema in schemas.documents().items()
        if not (schemas.SCHEMAS_ROOT / relative).is_file()
        or (schemas.SCHEMAS_ROOT / relative).read_text(encoding="utf-8") != schemas.render(schema)
    ]
    assert not stale, f"run `python -m services.synthesis.schemas` to refresh {stale}"
    assert {f"specs/{name}.schema.json" for name in registry()} <= set(schemas.documents())


def test_a_compiled_artefact_satisfies_its_schemas():
    manifest, files = compile_artefact(TINY["name"], TINY["kind"], TINY["spec"], validation_samples=20)
    manifest = {**manifest, "version": 1}
    for schema_file, document in (
        ("law.schema.json", json.loads(files["law.json"])),
        ("manifest.schema.json", manifest),
    ):
        schema = json.loads((schemas.SCHEMAS_ROOT / "artefact" / schema_file).read_text())
        errors = [str(e) for e in jsonschema_rs.validator_for(schema).iter_errors(document)]
        assert not errors, (schema_file, errors[:3])
    request = json.loads((schemas.SCHEMAS_ROOT / "specs" / "request.schema.json").read_text())
    assert jsonschema_rs.validator_for(request).is_valid(TINY)
    spec_schema = json.loads((schemas.SCHEMAS_ROOT / "specs" / "mpqp.schema.json").read_text())
    assert jsonschema_rs.validator_for(spec_schema).is_valid(TINY["spec"])
    assert not jsonschema_rs.validator_for(spec_schema).is_valid({**TINY["spec"], "bogus": 1})


def test_the_same_spec_compiles_to_the_same_content(tmp_path):
    first = compile_artefact(TINY["name"], TINY["kind"], TINY["spec"], validation_samples=50)
    second = compile_artefact(TINY["name"], TINY["kind"], TINY["spec"], validation_samples=50)
    assert first[1] == second[1]  # every file, byte for byte
    assert first[0]["content_sha256"] == second[0]["content_sha256"]
    assert {k: v for k, v in first[0].items() if k != "build"} == {
        k: v for k, v in second[0].items() if k != "build"
    }
