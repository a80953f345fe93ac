"""Every bad-input case of ``fourwics hil`` through the CLI: exit code 2, one line on
stderr, no process started, no file written (the folder tree is the same afterwards)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil.cli import main


def _tree(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_size for p in sorted(root.rglob("*"))}


def _inputs(tmp: Path) -> dict[str, Path]:
    """Bad input files, and folders a run must not use."""
    neg = tmp / "negative_mass.json"
    neg.write_text(json.dumps({"m_c_kg": -10.0}))
    short = tmp / "short_road.csv"
    short.write_text("distance_m,left_m,right_m\n0,0,0\n5,0.01,0\n10,0,0\n")
    broken_cal = tmp / "broken_cal.json"
    broken_cal.write_text('{"kind": "4wics", "this is": "not a calibration"}')
    foreign = tmp / "foreign"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("mine")
    a_file = tmp / "a_file"
    a_file.write_text("not a folder")
    return {"neg": neg, "short": short, "cal": broken_cal, "foreign": foreign,
            "file": a_file}


CASES = [
    # (arguments, text the one line must hold); OUT is replaced by the out folder
    (["--params", "{neg}"], "m_c_kg must be > 0"),
    (["--scenario", "csv:{short}", "--duration", "5"], "needs 86.147 m"),
    (["--calibration", "{cal}"], "not a fourwics-calibration file"),
    (["--out", "{foreign}"], "is not empty and holds no fourwics run"),
    (["--out", "{file}"], "is not a directory"),
    (["--out", "{file}/sub"], "not writable"),
    (["--external", "centralized"], "not a controller node"),
    (["--duration", "-1"], "--duration must be > 0"),
    (["--logger-timeout", "0"], "--logger-timeout must be > 0 s"),
    (["--startup-timeout", "-5"], "--startup-timeout must be > 0 s"),
    (["--scenario", "moon"], "unknown scenario"),
    (["--bus", "nosuchiface:x"], "unknown python-can interface"),
    (["--bus", "socketcan:can0@500000"], "ip link set can0 type can bitrate 500000"),
    (["--params", "/nonexistent/params.json"], "/nonexistent/params.json"),
]


@pytest.mark.parametrize(("args", "text"), CASES, ids=[c[1][:28] for c in CASES])
def test_bad_input_exits_2_one_line_nothing_started_nothing_written(
    tmp_path: Path, no_processes: list[str], capsys: pytest.CaptureFixture[str],
    args: list[str], text: str,
) -> None:
    files = {k: str(v) for k, v in _inputs(tmp_path).items()}
    argv = ["hil", "--clock", "lockstep", "--out", str(tmp_path / "out")]
    argv += [a.format(**files) for a in args]
    before = _tree(tmp_path)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert text in err
    assert no_processes == []
    assert _tree(tmp_path) == before  # no new file, nothing removed


def test_bad_input_through_the_real_command(tmp_path: Path) -> None:
    """The installed command line (no monkeypatching): rc 2, one line, no folder."""
    files = _inputs(tmp_path)
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "hil.cli", "hil", "--params", str(files["neg"]),
                          "--out", str(out)], capture_output=True, text=True, timeout=60,
                         check=False)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "fourwics hil: error: vehicle parameter m_c_kg must be > 0, got -10.0"]
    assert not out.exists()


def test_version_names_calibrations_and_dbc_hash(capsys: pytest.CaptureFixture[str]) -> None:
    import hashlib

    from firmware_py.comm.codec import DBC_PATH

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("fourwics ")
    assert "calibration 4wics: 4wics-paper-" in out and "calibration centralized: " in out
    assert hashlib.sha256(DBC_PATH.read_bytes()).hexdigest() in out
    assert "build: pure (0 of 9 hot modules compiled)" in out  # no compiled module here
