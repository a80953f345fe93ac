"""HIL report from a synthetic MCAP: body series decoding, 50 Hz metrics, targets, files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from firmware_py.comm import codec
from hil.mcap_log import CodecFrameDecoder, McapCanWriter, read_frame_arrays
from hil.reports.hil_run import (
    BodySeries,
    body_series,
    evaluate_targets,
    metrics_50hz,
    ride_comparison,
    write_report,
)
from hil.runtime.config import RunConfig

T0 = 1_700_000_000 * 10**9
PERIOD = 20_000_000
F_HZ = 2.0  # body test signal frequency
AMP = 0.8  # m/s^2


def _body(k: int) -> dict[str, dict[str, float]]:
    t = k * 0.02
    a = AMP * math.sin(2 * math.pi * F_HZ * t)
    return {
        "BodyImu1": {"AccZ": a, "AccY": 0.1 * a, "DriverAccZ": 1.2 * a, "CycleIndex": k % 16},
        "BodyImu2": {"PitchAcc": 0.5 * a, "RollAcc": 0.25 * a, "YawAcc": 0.05 * a,
                     "CycleIndex": k % 16},
    }


def write_synthetic(path: Path, n: int, *, drop: set[int] = frozenset(),  # type: ignore[assignment]
                    target_jitter_ns: int = 0, seed: int = 1) -> None:
    """n cycles of BodyImu1/2 and CenterTargetsZ (jittered by up to target_jitter_ns)."""
    rng = np.random.default_rng(seed)
    enc = {n_: codec.Encoder(n_) for n_ in ("BODY", "CENTER")}
    with McapCanWriter(path, decoder=CodecFrameDecoder()) as w:
        for k in range(n):
            t = T0 + k * PERIOD
            for msg, sig in _body(k).items():
                fid, data = enc["BODY"].encode(msg, sig)
                if k not in drop:
                    w.write_frame(fid, data, log_time_ns=t + 100_000)
            fid, data = enc["CENTER"].encode("CenterTargetsZ", {
                "AccZ_FR": 0.0, "AccZ_FL": 0.0, "AccZ_RR": 0.0, "AccZ_RL": 0.0,
                "CycleIndex": k % 16})
            jit = int(rng.integers(0, target_jitter_ns + 1)) if target_jitter_ns else 0
            w.write_frame(fid, data, log_time_ns=t + 500_000 + jit)


def test_body_series_decodes_the_sent_values(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_synthetic(path, 250)
    s = body_series(read_frame_arrays(path))
    assert s.cycles == 250
    expected = np.array([_body(k)["BodyImu1"]["DriverAccZ"] for k in range(250)])
    # CAN quantisation 0.001 m/s^2: at most half a step off
    assert np.max(np.abs(s.values["driver"] - expected)) <= 0.0005 + 1e-12
    assert s.filled["driver"] == 0
    m = metrics_50hz(s.values)
    assert m["rms"]["heave"] == pytest.approx(AMP / math.sqrt(2), rel=0.01)
    assert m["peak"]["driver"] == pytest.approx(1.2 * AMP, rel=0.01)
    # a 2 Hz sine: its energy sits in the 2 Hz band
    bands = m["band_rms"]["heave"]
    assert bands["2"] > 10 * max(bands["5"], bands["8"])


def test_lost_frames_are_held_and_counted_in_realtime(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    # 20 consecutive cycles lost: more than one AliveCounter turn, recovered from log time
    write_synthetic(path, 200, drop={50, *range(100, 120)})
    s = body_series(read_frame_arrays(path), realtime=True)
    assert s.cycles == 200
    assert s.filled["heave"] == 21
    assert s.values["heave"][50] == s.values["heave"][49]


def test_ride_comparison_against_identical_offline_is_zero(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_synthetic(path, 300)
    s = body_series(read_frame_arrays(path))
    offline = {k: v.copy() for k, v in s.values.items()}
    offline["heave"] = offline["heave"] * 1.10  # 10 % more heave offline
    _, off = ride_comparison(s, offline, {"weighted_rms_driver": 0.5},
                             {"metrics": {"weighted_rms_driver": 0.51}})
    assert off["samples_compared"] == 300
    assert off["difference_percent"]["rms"]["driver"] == pytest.approx(0.0, abs=1e-9)
    assert off["difference_percent"]["rms"]["heave"] == pytest.approx(100 * (1 / 1.1 - 1))
    assert off["difference_percent"]["weighted_rms_driver"] == pytest.approx(2.0)
    assert off["max_abs_rms_difference_percent"] == pytest.approx(100 * (1 - 1 / 1.1))


def _cfg(clock: str = "realtime") -> RunConfig:
    return RunConfig(clock=clock, duration_s=6.0)


def test_targets_pass_and_fail_on_measured_values() -> None:
    good = {
        "messages": {"CenterTargetsZ": {"jitter_ms": {"p99": 0.1, "max": 1.5},
                                        "deadline_misses": 0, "lost_frames": 0,
                                        "crc_errors": 0}},
        "nodes": {"CENTER": {"deadline_misses_last": 0}},
        "chains": {"sensor_to_command": {"FR": {"p99_us": 800.0}, "FL": {"p99_us": 900.0}},
                   "command_to_applied": {"FR": {"p99_us": 300.0}}},
        "processes": {"center": {"cpu_percent_run": 4.0}, "local_fr": {"cpu_percent_run": 3.0},
                      "local_fl": {"cpu_percent_run": 3.0}, "local_rr": {"cpu_percent_run": 3.0},
                      "local_rl": {"cpu_percent_run": 3.0}, "plant": {"cpu_percent_run": 40.0}},
        "offline": {"max_abs_rms_difference_percent": 1.0},
        "schedule": {"total_misses": 0},
        "let": {"miss_count": 0, "explained": True, "vs_offline": {"equal": 6, "compared": 6},
                "missed_cycle_fraction": 0.0},
        "coverage": {"passed": True, "missing": [],
                     "let_records": {"present": ["CENTER"], "missing": []},
                     "observer": {"passed": True, "checked": 10, "disagreements": 0}},
    }
    t = evaluate_targets(good, _cfg())
    assert t["all_pass"] is True
    assert t["sensor_to_command_p99_ms"]["value"] == pytest.approx(0.9)
    bad = json.loads(json.dumps(good))
    bad["messages"]["CenterTargetsZ"]["jitter_ms"]["p99"] = 0.5
    bad["chains"]["sensor_to_command"]["FL"]["p99_us"] = 1500.0
    bad["processes"]["local_fr"]["cpu_percent_run"] = 12.0
    bad["messages"]["CenterTargetsZ"]["lost_frames"] = 2
    bad["offline"]["max_abs_rms_difference_percent"] = 7.0
    t = evaluate_targets(bad, _cfg())
    for name in ("center_target_jitter_p99_ms", "sensor_to_command_p99_ms",
                 "controller_cpu_percent", "lost_frames", "ride_vs_offline_percent"):
        assert t[name]["pass"] is False, name
    assert t["center_target_jitter_max_ms"]["pass"] is True
    assert t["all_pass"] is False
    # lockstep: wall-clock jitter and CPU are not applicable, ride still is
    t = evaluate_targets(bad, _cfg("lockstep"))
    assert t["center_target_jitter_p99_ms"]["pass"] is None
    assert t["controller_cpu_percent"]["pass"] is None
    assert t["ride_vs_offline_percent"]["pass"] is False


def test_write_report_from_log_alone(tmp_path: Path) -> None:
    write_synthetic(tmp_path / "run.mcap", 300, target_jitter_ns=3_000_000)
    (tmp_path / "run_config.json").write_text(_cfg().to_json())
    report = write_report(tmp_path)
    for key in ("messages", "chains", "bus_load", "nodes", "ride", "offline", "processes",
                "targets", "config", "lockstep"):
        assert key in report, key
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["ride"]["cycles"] == 300
    # jitter up to 3 ms between consecutive frames: the max target fails
    assert on_disk["targets"]["center_target_jitter_max_ms"]["pass"] is False
    md = (tmp_path / "report.md").read_text()
    assert "| center_target_jitter_max_ms | FAIL |" in md
    assert (tmp_path / "plots" / "center_target_jitter.png").stat().st_size > 0
    assert (tmp_path / "plots" / "body_hil_vs_offline.png").stat().st_size > 0


def test_empty_body_series_gives_no_comparison() -> None:
    ride, off = ride_comparison(BodySeries({}, 0, {}, {}), {}, None, None)
    assert off["samples_compared"] == 0
    assert ride["weighted_rms_driver"] is None


def _run_folder(tmp_path: Path, status: str, sim_s: float, duration_s: float = 20.0) -> Path:
    """A run folder in the current layout whose nodes/processes.json says ``status``."""
    write_synthetic(tmp_path / "run.mcap", 90)
    nodes = tmp_path / "nodes"
    nodes.mkdir()
    (nodes / "run_config.json").write_text(RunConfig(clock="lockstep",
                                                     duration_s=duration_s).to_json())
    (nodes / "processes.json").write_text(json.dumps(
        {"status": status, "message": f"test: {status}", "failed_node": None, "sim_s": sim_s,
         "processes": {}}))
    return tmp_path


def test_interrupted_run_is_never_a_pass_and_says_so_first(tmp_path: Path) -> None:
    from hil.cli import main

    out = _run_folder(tmp_path, "interrupted", 1.8)
    report = write_report(out, plots=False)
    assert report["run"]["status"] == "interrupted"
    assert report["run"]["simulated_s"] == 1.8 and report["run"]["requested_duration_s"] == 20
    assert report["targets"]["all_pass"] is False
    assert "interrupted" in report["targets"]["all_pass_note"]
    head = (out / "report.md").read_text().splitlines()[:4]
    assert head[2].startswith("**Run INTERRUPTED: the targets are not met**"), head
    assert "simulated 1.8 s of 20 s requested" in head[3]
    # rebuilding the report later keeps the verdict (and the exit code says so)
    assert main(["hil", "--report-only", "--no-offline", "--no-plots", "--out", str(out)]) == 1
    assert json.loads((out / "report.json").read_text())["run"]["status"] == "interrupted"


def test_completed_run_with_silent_controllers_fails_on_what_is_missing(tmp_path: Path) -> None:
    # the log holds the body ECU's IMU frames and the center's targets, nothing else: a
    # completed run whose locals, wheel ECUs and sensors were silent
    out = _run_folder(tmp_path, "completed", 1.8, duration_s=1.8)
    report = write_report(out, plots=False)
    assert report["run"]["status"] == "completed"
    assert (out / "report.md").read_text().splitlines()[2].startswith("**Run completed**")
    t = report["targets"]
    assert t["lost_frames"]["pass"] is True  # no counter gaps in what is there
    assert t["log_coverage"]["pass"] is False and t["all_pass"] is False
    missing = t["log_coverage"]["value"]["missing"]
    assert "LocalCmd_FR: in 0 of 89 complete cycles (absent from the log)" in missing
    assert not any(m.startswith(("BodyImu1", "CenterTargetsZ")) for m in missing)
    assert any(m.startswith("chain sensor_to_command") for m in missing)
    # no node wrote a LET record
    assert t["let_records"]["pass"] is False
    assert "center: no LET record" in t["let_records"]["note"]


def test_run_verdict_and_a_run_without_a_log(tmp_path: Path) -> None:
    from hil.reports.hil_run import run_verdict, write_no_log_report

    empty = {"status": "completed", "message": "", "frames_logged": 0}
    assert run_verdict(empty) == (False, "the log holds no frames")
    assert run_verdict({**empty, "frames_logged": 5}) == (True, "")
    report = write_no_log_report(tmp_path, {"status": "crashed", "message": "logger exited "
                                            "with code 1\nstderr...", "sim_s": 0.0},
                                 {"logger": {"exit_code": 1}}, "no log run.mcap")
    assert report["targets"]["all_pass"] is False and report["run"]["status"] == "crashed"
    md = (tmp_path / "report.md").read_text().splitlines()
    assert md[2] == "**Run CRASHED: the targets are not met**: logger exited with code 1."
    assert "| logger | 1 |" in md


def test_jitter_and_latency_targets_are_ratios_to_the_floors_measured() -> None:
    report = {
        "messages": {"CenterTargetsZ": {"jitter_ms": {"p99": 0.5, "max": 1.5}}},
        "chains": {"sensor_to_command": {"FR": {"p99_us": 1100.0}}},
        "transport_floor": {"measured": True, "one_hop_us": {"p50": 250.0, "p99": 400.0}},
        "timer_floor": {"measured": True, "latency_us": {"p50": 40.0, "p99": 120.0}},
    }
    t = evaluate_targets(report, _cfg())
    # 2 x (120 + 400 - 250) us = 0.54 ms; 3 x 400 us = 1.2 ms
    assert t["center_target_jitter_p99_ms"]["pass"] is True
    assert "0.540 ms" in t["center_target_jitter_p99_ms"]["limit"]
    assert t["sensor_to_command_p99_ms"]["pass"] is True
    assert "1.200 ms" in t["sensor_to_command_p99_ms"]["limit"]
    report["timer_floor"]["latency_us"]["p99"] = 60.0  # 0.42 ms: the 0.5 ms fails
    report["transport_floor"]["one_hop_us"]["p99"] = 350.0  # 1.05 ms: 1.1 ms fails
    t = evaluate_targets(report, _cfg())
    assert t["center_target_jitter_p99_ms"]["pass"] is False
    assert t["sensor_to_command_p99_ms"]["pass"] is False
    del report["timer_floor"]  # without both floors: the absolute 0.2 ms
    assert "no floors" in evaluate_targets(report, _cfg())["center_target_jitter_p99_ms"][
        "limit"]


def test_the_report_gives_command_arrival_and_the_smallest_apply_delay(tmp_path: Path
                                                                        ) -> None:
    """Per wheel the commands' arrival after t_k (the plant's stamps) in percentiles, and
    the smallest whole-ms D_apply whose LET windows every frame of the run fell in."""
    write_synthetic(tmp_path / "run.mcap", 200)
    (tmp_path / "run_config.json").write_text(_cfg().to_json())
    arrivals = [2_000 + 10 * (k % 250) for k in range(200)]  # 2.0 .. 4.49 ms
    plant = {"t0_epoch_ns": T0, "command_arrival_us": {"LocalCmd_FR": arrivals,
                                                        "LocalCmd_RL": [3_000] * 200}}
    (tmp_path / "plant_result.json").write_text(json.dumps(plant))
    arr = write_report(tmp_path, plots=False)["let"]["arrival"]
    fr = arr["command_arrival_ms"]["LocalCmd_FR"]
    assert fr["n"] == 200 and fr["max"] == pytest.approx(3.99)
    assert fr["p50"] == pytest.approx(np.percentile(arrivals, 50) / 1e3)
    assert fr["p99.9"] <= fr["max"] and fr["p99"] <= fr["p99.9"]
    assert arr["latest_arrival_ms"]["CenterTargetsZ"] == pytest.approx(0.5)
    assert arr["smallest_apply_delay_ms"] == 4.0  # commands in by 3.99 ms
    plant["command_arrival_us"]["LocalCmd_RL"][7] = 6_200
    (tmp_path / "plant_result.json").write_text(json.dumps(plant))
    report = write_report(tmp_path, plots=False)
    assert report["let"]["arrival"]["smallest_apply_delay_ms"] == 7.0
    assert "smallest D_apply this run would have met with 0 misses: 7 ms" in (
        tmp_path / "report.md").read_text()


def test_smallest_apply_delay_follows_every_window() -> None:
    from hil.analysis.let import smallest_apply_delay_ns

    ms = 1_000_000
    latest = {"BodyPreview": ms // 2, "CenterTargetsZ": 1 * ms, "WheelSensor_FR": 2 * ms,
              "LocalCmd_FR": 4 * ms + 500_000, "LocalReport_FR": 15 * ms}
    assert smallest_apply_delay_ns(latest, 20 * ms, "time-triggered") == 5 * ms
    # the locals take their inputs one hop before D_apply, the center two
    assert smallest_apply_delay_ns({**latest, "WheelSensor_FR": 4 * ms + 100},
                                   20 * ms, "time-triggered") == 6 * ms
    assert smallest_apply_delay_ns({**latest, "BodyPreview": 5 * ms}, 20 * ms,
                                   "time-triggered") == 8 * ms
    assert smallest_apply_delay_ns({**latest, "LocalCmd_FR": 20 * ms}, 20 * ms,
                                   "time-triggered") is None
