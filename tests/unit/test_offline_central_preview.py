"""centralized-preview in the offline co-simulation: the preview 4WICS's center gets makes
the centralized LQG better on the same road (the paper's sensor and a look-ahead one)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from design.calibrate import DesignSettings, design_central_with_preview
from hil.reports.offline import compare_markdown, compare_report, run_compare
from hil.sim.offline import SimConfig, result_metrics, run_offline
from plant_sim.params import PAPER


def metrics(controller: str, duration_s: float, seed: int, cal: Path | None = None
            ) -> dict:
    # at the calibration's D_apply, the delay both designs were designed for
    return result_metrics(run_offline(SimConfig(scenario="c-road", controller=controller,
                                                duration_s=duration_s, seed=seed,
                                                calibration_path=cal)))


def test_wheelbase_preview_beats_the_centralized_lqg_on_c_road() -> None:
    base = metrics("centralized", 30.0, 0)
    pre = metrics("centralized-preview", 30.0, 0)
    assert pre["rms"]["driver"] < base["rms"]["driver"]
    # the rear road known 0.17 s ahead: heave and pitch are where it shows
    assert pre["rms"]["heave"] < 0.95 * base["rms"]["heave"]
    assert pre["rms"]["pitch"] < 0.92 * base["rms"]["pitch"]
    assert sum(pre["lift_off_steps"][2:]) < sum(base["lift_off_steps"][2:])


def test_a_look_ahead_sensor_lowers_driver_rms_and_every_tire_load(tmp_path: Path) -> None:
    cal = design_central_with_preview(PAPER, DesignSettings(preview_lookahead_m=3.0))
    assert cal["centralized_preview"]["n_front"] > 1  # front road ahead is in the design
    path = tmp_path / "centralized-preview-3m.json"
    path.write_text(json.dumps(cal))
    base = metrics("centralized", 15.0, 3)
    pre = metrics("centralized-preview", 15.0, 3, path)
    assert pre["rms"]["driver"] < 0.95 * base["rms"]["driver"]
    for w, load in pre["dynamic_tire_load_ratio"].items():
        assert load < base["dynamic_tire_load_ratio"][w], w


@pytest.mark.parametrize("speed_kmh", [30.0, 90.0])
def test_other_speeds_run_with_the_60_kmh_design(speed_kmh: float) -> None:
    res = run_offline(SimConfig(scenario="c-road", controller="centralized-preview",
                                speed_kmh=speed_kmh, duration_s=4.0, seed=1))
    stats = res.controller_stats["central_preview_clamped_samples"]
    assert (stats > 0) == (speed_kmh > 63.0)  # 90 km/h: the rear chain's end is not seen yet
    base = run_offline(SimConfig(scenario="c-road", controller="passive", speed_kmh=speed_kmh,
                                 duration_s=4.0, seed=1))
    assert result_metrics(res)["rms"]["heave"] < result_metrics(base)["rms"]["heave"]


def test_compare_reports_4wics_against_the_fair_baseline_on_every_metric() -> None:
    rep = compare_report(run_compare("bump", duration_s=2.0))
    c = rep["controllers"]
    r = rep["ratio_4wics_to_centralized_preview"]
    a, b = c["4wics"], c["centralized-preview"]
    for sig in ("driver", "heave", "pitch", "roll"):
        assert r["rms"][sig] == pytest.approx(a["rms"][sig] / b["rms"][sig])
    assert r["max_travel_m"] == pytest.approx(a["max_travel_m"] / b["max_travel_m"])
    assert r["dynamic_tire_load_ratio"]["RR"] == pytest.approx(
        a["dynamic_tire_load_ratio"]["RR"] / b["dynamic_tire_load_ratio"]["RR"])
    assert r["band_rms"]["pitch"]["3"] == pytest.approx(
        a["band_rms"]["pitch"]["3"] / b["band_rms"]["pitch"]["3"])
    assert "center_clipped_fraction" not in r  # a setting of 4WICS, not a shared metric
    for name, m in c.items():
        cost = m["reference_cost"]
        assert cost["total"] == pytest.approx(sum(v for k, v in cost.items() if k != "total"))
        assert cost["total"] > 0.0, name
    # the design cost the centralized controllers minimise is far below the passive car's
    assert c["centralized-preview"]["reference_cost"]["total"] < 0.5 * c["passive"][
        "reference_cost"]["total"]
    md = compare_markdown(rep)
    assert "4WICS / centralized-preview" in md and "the one cost" in md


def test_sweep_md_has_the_fair_baseline_column() -> None:
    from hil.reports.sweep import sweep_markdown

    rows = [{"road": "iso-C", "speed_kmh": 60.0, "payload_kg": 0.0, "seed": s,
             "controller": c, "rms": {"driver": v}}
            for s, (a, b) in enumerate(((0.50, 0.52), (0.55, 0.50)))
            for c, v in (("4wics", a), ("centralized-preview", b))]
    grid = {"duration_s": 10.0, "roads": ["iso-C"], "speeds_kmh": [60.0], "payloads_kg": [0.0],
            "seeds": [0, 1], "controllers": ["4wics", "centralized-preview"]}
    stats = {"cases_total": 4, "cases_run": 4, "cases_skipped": 0, "cases_failed": 0}
    md = sweep_markdown(rows, grid, stats)
    header = next(x for x in md.splitlines() if x.startswith("| road |"))
    assert "4WICS/centralized-preview | spread" in header
    line = next(x for x in md.splitlines() if x.startswith("| iso-C | 60 | 0 |"))
    med = (0.50 / 0.52 + 0.55 / 0.50) / 2
    assert line.endswith(f"| {med:.3f} | [{0.50 / 0.52:.3f}, {0.55 / 0.50:.3f}] |")
    assert line.count("|") == header.count("|")
