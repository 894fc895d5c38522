"""The synthesis commands: compile locally and through a server, list, show, verify."""

from __future__ import annotations

import argparse
import json

import pytest

from services.synthesis import commands

from .test_api import TINY


def run(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="empc")
    subparsers = parser.add_subparsers(dest="command", required=True)
    commands.register(subparsers)
    commands.register_serve(subparsers.add_parser("serve").add_subparsers(dest="service", required=True))
    args = parser.parse_args(list(argv))
    return args.func(args)


@pytest.fixture
def spec_file(tmp_path):
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(TINY))
    return path


def test_compile_locally_then_browse(tmp_path, spec_file, capsys):
    store = str(tmp_path / "store")
    assert run("compile", str(spec_file), "--store", store) == 0
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["name"] == "tiny" and manifest["version"] == 1 and manifest["n_regions"] == 9
    assert run("compile", str(spec_file), "--store", store) == 0  # same spec: the stored version
    assert json.loads(capsys.readouterr().out)["version"] == 1
    assert run("artefacts", "list", "--store", store) == 0
    assert capsys.readouterr().out.startswith("tiny\tversions 1")
    assert run("artefacts", "show", "tiny", "--store", store, "--file", "controller.h") == 0
    assert "controller_evaluate" in capsys.readouterr().out
    assert run("artefacts", "verify", "--store", store) == 0
    assert "tiny/1: ok" in capsys.readouterr().out
    (tmp_path / "store" / "tiny" / "1" / "controller.c").write_text("int tampered;\n")
    assert run("artefacts", "verify", "tiny", "--store", store) == 1
    assert "REFUSED" in capsys.readouterr().out


def test_compile_rejects_a_bad_spec(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**TINY, "spec": {**TINY["spec"], "H": [[1.0, 2.0], [3.0, 4.0]]}}))
    assert run("compile", str(bad), "--store", str(tmp_path / "store")) == 2
    assert "spec.H: H must be symmetric" in capsys.readouterr().err


def test_compile_through_the_server(server, spec_file, capsys):
    assert run("compile", str(spec_file), "--server", server.url) == 0
    captured = capsys.readouterr()
    manifest = json.loads(captured.out)
    assert manifest["name"] == "tiny" and manifest["n_regions"] == 9
    assert "regions" in captured.err  # the progress line
