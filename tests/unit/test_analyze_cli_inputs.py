"""``fourwics analyze`` on other formats and on bad input: one line and exit code 2, or a
report that says what is missing; never a traceback."""

from __future__ import annotations

import json
from pathlib import Path

import can
import pytest

from hil import cli
from hil.bench.timing import generate_log
from hil.mcap_log import iter_frames


@pytest.fixture()
def fourwics(monkeypatch: pytest.MonkeyPatch):  # noqa: ANN201 - returns the CLI main
    monkeypatch.setattr(cli, "COMMAND_MODULES", ("analyze",))
    return cli.main


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A synthetic 4WICS log as MCAP and as a two-channel candump file."""
    tmp = tmp_path_factory.mktemp("inputs")
    mcap = tmp / "run.mcap"
    generate_log(mcap, 4000)
    log = tmp / "bench.log"
    with can.Logger(str(log)) as w:
        for i, fr in enumerate(iter_frames(mcap)):
            w.on_message_received(can.Message(
                timestamp=fr.log_time_ns / 1e9, arbitration_id=fr.arbitration_id,
                is_extended_id=False, data=fr.data, channel="can0" if i % 50 else "can1"))
    return {"mcap": mcap, "log": log}


def one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    return err


def test_candump_log_with_channel_map(fourwics, logs, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    out = tmp_path / "r.json"
    code = fourwics(["analyze", str(logs["log"]), "--channel-map", "can0=chassis,can1=aux",
                     "--bitrate", "chassis=1000000", "--json", str(out), "--md",
                     str(tmp_path / "r.md")])
    assert code == 0
    report = json.loads(out.read_text())
    assert report["source"]["format"] == "candump"
    assert report["source"]["channels_in_log"] == ["can1", "can0"]
    assert sorted(report["bus_load"]["channels"]) == ["aux", "chassis"]
    assert report["bus_load"]["channels"]["chassis"]["bitrate_bps"] == 1_000_000
    assert report["bus_load"]["channels"]["aux"]["bitrate_bps"] == 500_000
    assert report["chains"]["command_to_applied"]["FR"]["count"] > 0
    text = capsys.readouterr().out
    assert "candump -L: host receive time" in text
    assert "host receive time" in (tmp_path / "r.md").read_text()


def test_unknown_extension_exits_2(fourwics, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    path = tmp_path / "trace.xyz"
    path.write_text("whatever")
    assert fourwics(["analyze", str(path)]) == 2
    assert "unknown log format .xyz" in one_line_error(capsys)


def test_damaged_files_exit_2(fourwics, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    for name, content in (("x.blf", b"no blf"), ("x.mcap", b"no mcap"),
                          ("x.log", b"no candump\n"), ("x.asc", b"\x00\x01\x02")):
        (tmp_path / name).write_bytes(content)
        assert fourwics(["analyze", str(tmp_path / name)]) == 2, name
        one_line_error(capsys)


def test_truncated_log_is_reported_as_such(fourwics, logs, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    raw = logs["log"].read_bytes()
    cut = tmp_path / "cut.log"
    cut.write_bytes(raw[: len(raw) // 2 + 5])
    out = tmp_path / "r.json"
    assert fourwics(["analyze", str(cut), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["log"]["truncated"] and report["source"]["stopped_early"]
    assert "is cut" in report["warnings"][0]
    assert "warning: log incomplete" in capsys.readouterr().out


def test_a_dbc_that_does_not_match_warns(fourwics, logs, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    dbc = tmp_path / "other.dbc"
    dbc.write_text('VERSION ""\nNS_ :\nBS_:\nBU_: A\nBO_ 1000 Other: 8 A\n'
                   ' SG_ X : 0|8@1+ (1,0) [0|255] "" A\n')
    out = tmp_path / "r.json"
    assert fourwics(["analyze", str(logs["mcap"]), "--dbc", str(dbc), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["unknown_share"] == 1.0 and report["chains"] == {}
    assert "100 % of the frames have ids the DBC does not define" in capsys.readouterr().out


def test_channel_map_naming_no_channel_exits_2(fourwics, logs, capsys) -> None:  # noqa: ANN001
    assert fourwics(["analyze", str(logs["log"]), "--channel-map", "can7=chassis"]) == 2
    err = one_line_error(capsys)
    assert "names no channel of the log" in err and "can0" in err


def test_partly_matching_channel_map_is_a_warning(fourwics, logs, capsys) -> None:  # noqa: ANN001
    assert fourwics(["analyze", str(logs["log"]), "--channel-map", "can0=a,can9=b"]) == 0
    assert "names channels not in the log: can9" in capsys.readouterr().out


@pytest.mark.parametrize("args,needle", [
    (["--dbc", "missing.dbc"], "no such DBC file"),
    (["--dbc", "BADDBC"], "not a readable CAN database"),
    (["--chains", "missing.toml"], "no such chains file"),
    (["--channel-map", "can0"], "LOG_CHANNEL=BUS"),
    (["--bitrate", "fast"], "not a bit rate"),
    (["--data-bitrate", "5"], "--data-bitrate"),
    (["--deadline-factor", "0.5"], "--deadline-factor"),
])
def test_bad_options_exit_2(fourwics, logs, tmp_path: Path, capsys, args, needle) -> None:  # noqa: ANN001
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc\x00")
    args = [str(bad) if a == "BADDBC" else a for a in args]
    assert fourwics(["analyze", str(logs["log"]), *args]) == 2
    assert needle in one_line_error(capsys)
