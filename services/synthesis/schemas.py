"""The JSON Schemas this service owns, exported from its pydantic models into ``schemas/``.

    python -m services.synthesis.schemas          # rewrite schemas/specs/* and schemas/artefact/manifest.*

``schemas/artefact/law.schema.json`` describes the law file of ``services.explicit`` and is written by
hand (the law is a plain dict, not a model); a test validates real law files against it.
"""

from __future__ import annotations

import json
import pathlib
import sys
from typing import Any

from .kinds import registry
from .models import ControllerRequest, Manifest

SCHEMAS_ROOT = pathlib.Path(__file__).resolve().parents[2] / "schemas"
DRAFT = "https://json-schema.org/draft/2020-12/schema"


def _document(schema: dict[str, Any], identifier: str) -> dict[str, Any]:
    return {"$schema": DRAFT, "$id": identifier, **schema}


def documents() -> dict[str, dict[str, Any]]:
    """Relative path under ``schemas/`` -> schema, for every exported schema."""
    docs = {
        "specs/request.schema.json": _document(ControllerRequest.model_json_schema(), "empc:specs/request"),
        "artefact/manifest.schema.json": _document(Manifest.model_json_schema(), "empc:artefact/manifest"),
    }
    for kind in registry().values():
        docs[f"specs/{kind.name}.schema.json"] = _document(kind.spec_model.model_json_schema(),
                                                           f"empc:specs/{kind.name}")
    return docs


def render(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def write(root: pathlib.Path = SCHEMAS_ROOT) -> list[pathlib.Path]:
    written = []
    for relative, schema in documents().items():
        path = root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(render(schema), encoding="utf-8")
        written.append(path)
    return written


if __name__ == "__main__":
    for path in write(pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else SCHEMAS_ROOT):
        print(path)
