"""``fourwics dbc``: message table and bus load output."""

from __future__ import annotations

import argparse
import json

import pytest

from hil.cli.commands import dbc


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    dbc.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_dbc_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["dbc", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    names = {m["name"]: m for m in data["messages"]}
    assert names["LocalCmd_FR"]["sender"] == "LOCAL_FR"
    assert names["Status_CENTER"]["cycle_ms"] == 500
    assert all(m["dlc"] in (8, 12, 16, 20, 32) and m["id"].startswith("0x")
               for m in data["messages"])
    assert all(m["fd"] == (m["dlc"] > 8) for m in data["messages"])
    assert data["bus_load"]["4wics"]["load_percent"] < 30
    assert data["bus_load"]["centralized"]["load_percent"] < 30
    assert data["bus_load"]["all"]["load_percent"] > data["bus_load"]["4wics"]["load_percent"]


def test_dbc_text(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["dbc"]) == 0
    out = capsys.readouterr().out
    assert "0x0A0" in out and "CenterTargetsZ" in out and "centralized" in out


def test_dbc_missing_file_is_user_error() -> None:
    from hil.cli import UserError

    with pytest.raises(UserError):
        _run(["dbc", "--dbc", "/nonexistent.dbc"])


def test_registered_in_cli(capsys: pytest.CaptureFixture[str]) -> None:
    # Passes once the lead adds "dbc" to hil.cli.COMMAND_MODULES.
    from hil.cli import main

    assert main(["dbc"]) == 0
    assert "LocalCmd_FR" in capsys.readouterr().out
