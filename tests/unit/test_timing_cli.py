"""``fourwics analyze``: report files, plots, summary and clean errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil import cli
from hil.bench.timing import generate_log


@pytest.fixture()
def fourwics(monkeypatch: pytest.MonkeyPatch):  # noqa: ANN201 - returns the CLI main
    monkeypatch.setattr(cli, "COMMAND_MODULES", ("analyze",))
    return cli.main


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "run.mcap"
    generate_log(path, 6000)
    return path


def test_reports_and_plots(fourwics, log: Path, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    out_json, out_md, plots = tmp_path / "r.json", tmp_path / "r.md", tmp_path / "plots"
    code = fourwics(["analyze", str(log), "--json", str(out_json), "--md", str(out_md),
                     "--plots", str(plots)])
    assert code == 0
    report = json.loads(out_json.read_text())
    assert report["frames_total"] == 6000
    assert report["run_metadata"]["source"] == "timing_bench"
    assert report["chains"]["command_to_applied"]["FR"]["unmatched"] == 0
    assert "| LocalCmd_FR |" in out_md.read_text()
    pngs = sorted(p.name for p in plots.glob("*.png"))
    assert "bus_load.png" in pngs and "latency_target_to_command.png" in pngs
    assert "period_LocalCmd.png" in pngs
    assert all((plots / p).read_bytes()[:4] == b"\x89PNG" for p in pngs)
    text = capsys.readouterr().out
    assert "6000 frames" in text and "bus load" in text and "target_to_command" in text


def test_cut_log_is_analysed_and_flagged(fourwics, log: Path, tmp_path: Path, capsys
                                         ) -> None:  # noqa: ANN001
    cut = tmp_path / "cut.mcap"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert fourwics(["analyze", str(cut)]) == 0
    assert "not closed cleanly" in capsys.readouterr().out


def test_missing_and_non_mcap_files_exit_2(fourwics, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    assert fourwics(["analyze", str(tmp_path / "nope.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err
    fake = tmp_path / "log.mcap"
    fake.write_text("date Mon Jan 1\n")
    assert fourwics(["analyze", str(fake)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    text = tmp_path / "log.asc"  # an ASC header without frames
    text.write_text("date Mon Jan 1\n")
    assert fourwics(["analyze", str(text)]) == 2
    assert "no frame could be read" in capsys.readouterr().err
