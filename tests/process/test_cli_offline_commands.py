"""``fourwics sim | compare | bench | design``: outputs and clean errors (exit 2, one line)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hil import cli
from plant_sim.params import PAPER

COMMANDS = ("sim", "compare", "bench", "design")


@pytest.fixture()
def fourwics(monkeypatch: pytest.MonkeyPatch):  # noqa: ANN201 - returns the CLI main
    monkeypatch.setattr(cli, "COMMAND_MODULES", COMMANDS)
    return cli.main


def test_sim_writes_json_with_the_right_keys(fourwics, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    out = tmp_path / "run.json"
    code = fourwics(["sim", "--scenario", "bump", "--controller", "4wics", "--seed", "2",
                     "--json", str(out)])
    assert code == 0
    data = json.loads(out.read_text())
    assert {"config", "calibration_version", "metrics", "events"} <= set(data)
    assert data["config"]["scenario"] == "bump" and data["config"]["controller"] == "4wics"
    assert data["config"]["speed_kmh"] == pytest.approx(30.0)
    assert data["config"]["seed"] == 2
    assert data["calibration_version"].startswith("4wics-")
    m = data["metrics"]
    assert {"rms", "weighted_rms_driver", "band_rms", "max_travel_m", "recovery_rate"} <= set(m)
    assert len(data["events"]["lift_off_steps"]) == 4
    text = capsys.readouterr().out
    assert "RMS driver" in text and "bump / 4wics" in text


def test_sim_options_reach_the_run(fourwics, tmp_path: Path) -> None:  # noqa: ANN001
    out = tmp_path / "run.json"
    assert fourwics(["sim", "--scenario", "c-road", "--controller", "passive", "--speed", "40",
                     "--duration", "1.5", "--apply-delay-ms", "5", "--quiet",
                     "--json", str(out)]) == 0
    cfg = json.loads(out.read_text())["config"]
    assert cfg["speed_kmh"] == 40.0 and cfg["duration_s"] == 1.5
    assert cfg["apply_delay_s"] == pytest.approx(0.005)
    assert cfg["sensor_noise"] is True and cfg["delay_warning"] is None  # passive: no design
    assert json.loads(out.read_text())["calibration_version"] is None


def test_sim_warns_when_d_apply_is_not_the_designs(fourwics, tmp_path: Path,  # noqa: ANN001
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.json"
    assert fourwics(["sim", "--scenario", "bump", "--duration", "0.2", "--apply-delay-ms", "3",
                     "--sensor-noise", "off", "--quiet", "--json", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    warning = [line for line in err if line.startswith("warning: D_apply 3 ms")]
    assert len(warning) == 1 and "designed for an input delay of 7 ms" in warning[0]
    cfg = json.loads(out.read_text())["config"]
    assert (cfg["apply_delay_s"], cfg["design_input_delay_s"]) == (0.003, 0.007)
    assert cfg["delay_warning"] == warning[0] and cfg["sensor_noise"] is False


def _params_file(tmp_path: Path, **values: object) -> str:
    p = tmp_path / "car.json"
    p.write_text(json.dumps(values))
    return str(p)


def _bad_calibration(tmp_path: Path) -> str:
    from firmware_py.calibration import default_calibration_path

    data = json.loads(default_calibration_path("4wics").read_text())
    data["center"]["lateral_reference"]["B"][0][0] = float("nan")
    p = tmp_path / "nan.json"
    p.write_text(json.dumps(data))
    return str(p)


def _nan_csv(tmp_path: Path) -> str:
    p = tmp_path / "road.csv"
    rows = ["distance_m,left_m,right_m"] + [f"{i},0.0,0.0" for i in range(60)]
    rows[10] = "9,nan,0.0"
    p.write_text("\n".join(rows) + "\n")
    return f"csv:{p}"


BAD = {
    "unknown scenario": (["--scenario", "moon"], "unknown scenario"),
    "unknown controller": (["--controller", "skyhook"], "unknown controller"),
    "negative speed": (["--speed", "-30"], "--speed must be"),
    "negative duration": (["--duration", "-1"], "--duration must be"),
    "nan duration": (["--duration", "nan"], "--duration must be"),
    "negative delay": (["--apply-delay-ms", "-2"], "--apply-delay-ms"),
    "delay between ticks": (["--apply-delay-ms", "2.5"], "whole number of 1 ms"),
    "delay over a period": (["--apply-delay-ms", "30"], "longer than one control period"),
    "missing calibration": (["--calibration", "/no/such.json"], "calibration file not found"),
    "wrong kind": (["--calibration", "firmware_py/calibration/centralized.json"],
                   "needs a '4wics' calibration"),
    "missing params": (["--params", "/no/such/params.json"], "not found"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_sim_bad_input_exits_2_with_one_line(fourwics, case: str, capsys, monkeypatch,
                                             ) -> None:  # noqa: ANN001
    monkeypatch.chdir(Path(__file__).resolve().parents[2])
    args, message = BAD[case]
    code = fourwics(["sim", "--scenario", "bump", "--duration", "0.5", *args])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("fourwics sim: error:")


@pytest.mark.parametrize("case", ["other vehicle", "nan calibration", "blow-up params",
                                  "nan road", "unknown param"])
def test_sim_bad_files_exit_2(fourwics, case: str, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    makers = {
        "other vehicle": lambda: ["--params", _params_file(tmp_path, m_c_kg=800.0)],
        "nan calibration": lambda: ["--calibration", _bad_calibration(tmp_path)],
        "blow-up params": lambda: ["--controller", "passive", "--params",
                                   _params_file(tmp_path, m_c_kg=1e-300)],
        "nan road": lambda: ["--scenario", _nan_csv(tmp_path), "--controller", "passive"],
        "unknown param": lambda: ["--params", _params_file(tmp_path, wings=2)],
    }
    args = makers[case]()
    code = fourwics(["sim", "--scenario", "bump", "--duration", "0.5", *args])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    expected = {"other vehicle": "designed for vehicle", "nan calibration": "non-finite",
                "blow-up params": "non-finite plant", "nan road": "not finite",
                "unknown param": "unknown vehicle parameter"}[case]
    assert expected in err


def test_sim_in_a_subprocess_has_no_traceback(tmp_path: Path) -> None:
    code = (f"import sys; from hil import cli; cli.COMMAND_MODULES = {COMMANDS!r}; "
            "sys.exit(cli.main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "sim", "--speed", "-5"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "--speed must be" in proc.stderr


def test_compare_bump_writes_json_markdown_and_figures(fourwics, tmp_path: Path, capsys
                                                       ) -> None:  # noqa: ANN001
    out = tmp_path / "cmp"
    assert fourwics(["compare", "--scenario", "bump", "--out", str(out), "--duration", "2"]) == 0
    data = json.loads((out / "compare.json").read_text())
    assert set(data["controllers"]) == {"passive", "centralized", "centralized-preview",
                                        "4wics", "locals-only"}
    assert set(data["reduction_vs_passive_percent"]) == {"centralized", "centralized-preview",
                                                         "4wics", "locals-only"}
    cc = data["center_contribution"]
    for sig in ("driver", "heave", "pitch", "roll"):
        want = (data["controllers"]["4wics"]["rms"][sig]
                / data["controllers"]["locals-only"]["rms"][sig])
        assert cc["rms_ratio"][sig] == pytest.approx(want)
    assert {"table2", "targets"} <= set(data)
    md = (out / "compare.md").read_text()
    assert "## Center layer contribution" in md and "## 4WICS / centralized-preview" in md
    assert "## Table 2 form" in md and ("PASS" in md or "FAIL" in md)
    for name in ("bump_driver", "bump_heave", "bump_pitch", "bump_roll", "bump_road"):
        assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    assert "4wics" in capsys.readouterr().out


def test_compare_road_has_issue_targets_and_psd_figures(fourwics, tmp_path: Path
                                                        ) -> None:  # noqa: ANN001
    out = tmp_path / "cmp"
    assert fourwics(["compare", "--scenario", "c-road", "--out", str(out), "--duration", "4",
                     "--quiet"]) == 0
    data = json.loads((out / "compare.json").read_text())
    t = data["targets"]
    for key in ("driver_rms_reduction", "heave_rms_reduction", "pitch_rms_reduction",
                "roll_rms_reduction", "travel_within_limit", "no_lift_off"):
        assert isinstance(t[key]["pass"], bool), key
    assert t["driver_rms_reduction"]["measured"] == pytest.approx(
        data["reduction_vs_passive_percent"]["4wics"]["driver"])
    for sig in ("driver", "heave", "pitch", "roll"):
        assert (out / f"psd_{sig}.png").is_file()
    assert (out / "road_profile.png").is_file()


def test_compare_bad_input_exits_2(fourwics, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    assert fourwics(["compare", "--scenario", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown scenario" in capsys.readouterr().err


def test_bench_json_keys(fourwics, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    out = tmp_path / "bench.json"
    assert fourwics(["bench", "--cycles", "30", "--runner-repeats", "0", "--json",
                     str(out)]) == 0
    data = json.loads(out.read_text())
    for key in ("center_us", "local_us", "locals_sequential_us", "locals_parallel_us",
                "centralized_us", "center_p99_us", "local_p99_us",
                "locals_sequential_p99_us", "locals_parallel_p99_us", "centralized_p99_us",
                "ratio_4wics_to_centralized", "ratio_4wics_sequential_to_centralized"):
        assert isinstance(data[key], float), key
    assert data["paper"]["reduction_percent"] == 70.6
    assert "70.6 %" in capsys.readouterr().out
    assert fourwics(["bench", "--cycles", "3"]) == 2


def test_design_prints_versions_and_radii(fourwics, tmp_path: Path, capsys, monkeypatch
                                          ) -> None:  # noqa: ANN001
    """The real design runs in tests/unit/test_design_calibration.py; here the shipped
    files stand in for its output so the command's own work (paths, summary) is tested
    quickly."""
    import design.calibrate
    from firmware_py.calibration import CALIBRATION_DIR

    def fake(params, out_dir, settings=None):  # noqa: ANN001, ANN202
        assert params == PAPER
        out_dir.mkdir(parents=True, exist_ok=True)
        return [Path(shutil.copy(CALIBRATION_DIR / f"{k}.json", out_dir))
                for k in ("4wics", "centralized")]

    monkeypatch.setattr(design.calibrate, "write_calibrations", fake)
    assert fourwics(["design", "--out", str(tmp_path / "cal")]) == 0
    text = capsys.readouterr().out
    from design.calibrate import CALIBRATION_VERSION

    assert f"4wics-paper-{CALIBRATION_VERSION}" in text
    assert f"centralized-paper-{CALIBRATION_VERSION}" in text
    assert text.count("closed-loop spectral radius") == 6
    assert text.count("worst relative residual") == 2
    assert (tmp_path / "cal" / "4wics.json").is_file()


def test_design_refuses_to_overwrite_shipped_files_for_another_vehicle(
        fourwics, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    assert fourwics(["design", "--params", _params_file(tmp_path, m_c_kg=800.0)]) == 2
    assert "pass --out" in capsys.readouterr().err
