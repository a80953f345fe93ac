"""Offline co-simulation: determinism, reductions vs passive, metrics, D_apply, miss lists."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_py.calibration import (
    DEFAULT_APPLY_DELAY_S,
    default_calibration_path,
    load_calibration,
)
from firmware_py.comm.codec import message_names
from firmware_py.signals import BodySensors, RoadPreview, VehicleMeasurements, WheelSensors
from hil.bench.build import HOT_MODULES
from hil.bench.compute import HierarchicalController, record_measurements, run_bench
from hil.reports.offline import compare_report, run_compare
from hil.sim.offline import SimConfig, SimResult, result_metrics, run_offline
from plant_sim.params import PAPER

SIGNALS = ("driver", "heave", "pitch", "roll")


def run(scenario: str, controller: str, duration: float, **kw: object) -> SimResult:
    return run_offline(SimConfig(scenario=scenario, controller=controller, duration_s=duration,
                                 **kw))  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def bump_runs() -> dict[str, SimResult]:
    return {c: run("bump", c, 3.0) for c in ("passive", "4wics")}


@pytest.fixture(scope="module")
def road_runs() -> dict[str, SimResult]:
    return {c: run("c-road", c, 12.0, seed=3) for c in ("passive", "4wics")}


def test_same_seed_gives_identical_runs() -> None:
    a = run("c-road", "4wics", 2.0, seed=5)
    b = run("c-road", "4wics", 2.0, seed=5)
    for key in a.series:
        np.testing.assert_array_equal(a.series[key], b.series[key])
    assert a.lift_off_steps == b.lift_off_steps
    c = run("c-road", "4wics", 2.0, seed=6)
    assert not np.array_equal(a.series["driver"], c.series["driver"])


@pytest.mark.parametrize("scenario", ["bump", "c-road"])
def test_4wics_reduces_rms_vs_passive(scenario: str, bump_runs: dict, road_runs: dict) -> None:
    runs = bump_runs if scenario == "bump" else road_runs
    mp, m4 = result_metrics(runs["passive"]), result_metrics(runs["4wics"])
    for sig in SIGNALS:
        assert m4["rms"][sig] < mp["rms"][sig], sig
    assert m4["weighted_rms_driver"] < mp["weighted_rms_driver"]


def test_metrics_keys_present(bump_runs: dict, road_runs: dict) -> None:
    m = result_metrics(road_runs["4wics"])
    for key in ("rms", "peak", "weighted_rms_driver", "band_rms", "max_travel_m",
                "max_tire_deflection_m", "force_rms_N", "bump_stop_steps", "lift_off_steps",
                "min_tire_load_N"):
        assert key in m, key
    assert set(m["rms"]) == {"driver", "heave", "pitch", "roll", "lateral", "yaw"}
    assert set(m["band_rms"]["driver"]) == {str(k) for k in range(1, 11)}
    mb = result_metrics(bump_runs["4wics"])
    assert set(mb["settling_time_s"]) == set(SIGNALS)
    assert set(mb["recovery_rate"]) == set(SIGNALS)
    assert result_metrics(bump_runs["passive"])["force_rms_N"] == 0.0


def test_commands_act_at_d_apply_and_until_then_the_previous_one() -> None:
    base = run("bump", "4wics", 1.2, apply_delay_s=0.0)
    late = run("bump", "4wics", 1.2)  # the calibration's D_apply
    assert late.apply_delay_s == pytest.approx(DEFAULT_APPLY_DELAY_S)
    assert base.apply_delay_s == 0.0
    assert late.delay_warning is None and "designed for an input delay of 7 ms" in str(
        base.delay_warning)
    f = late.series["force_N"]
    assert f.shape == base.series["force_N"].shape
    steps, d = 20, round(DEFAULT_APPLY_DELAY_S * 1e3)
    changed = 0
    for k in range(1, f.shape[0] // steps):
        s = k * steps
        np.testing.assert_array_equal(f[s:s + d], np.broadcast_to(f[s - 1], (d, 4)))
        np.testing.assert_array_equal(f[s + d:s + steps],
                                      np.broadcast_to(f[s + d], (steps - d, 4)))
        changed += int(np.any(f[s + d] != f[s - 1]))
    assert changed > 10
    assert not np.array_equal(base.series["driver"], late.series["driver"])


def test_apply_delay_must_be_tick_aligned_and_within_a_period() -> None:
    with pytest.raises(ValueError, match="apply delay longer"):
        run("bump", "4wics", 0.2, apply_delay_s=0.03)
    with pytest.raises(ValueError, match="whole number"):
        run("bump", "4wics", 0.2, apply_delay_s=0.0105)
    with pytest.raises(ValueError, match="apply delay"):
        SimConfig(apply_delay_s=-0.001)


def test_a_miss_list_changes_exactly_the_frames_after_it() -> None:
    """Re-simulating with misses: the targets of cycle 20 do not reach local_fr; it holds
    cycle 19's at its give-up instant, so its commands differ from cycle 20 on (its
    state), nothing before; the same misses give the same bytes again."""
    def frames(misses: tuple[tuple[str, int, str], ...]) -> dict[int, list[bytes]]:
        out: dict[int, list[bytes]] = {}
        run_offline(SimConfig(scenario="c-road", controller="4wics", duration_s=1.0,
                              misses=misses, development_keys=True),
                    on_frame=lambda t, s, fid, data: out.setdefault(fid, []).append(data))
        return out

    miss = (("LOCAL_FR", 20, "CenterTargetsZ"), ("LOCAL_FR", 20, "CenterTargetsY"))
    plain, missed, again = frames(()), frames(miss), frames(miss)
    assert missed == again
    cmd = 0x080  # LocalCmd_FR
    diff = [k for k, (a, b) in enumerate(zip(plain[cmd], missed[cmd], strict=True)) if a != b]
    assert diff and diff[0] == 20
    for fid, sent in plain.items():  # one frame per cycle each: nothing before cycle 20
        assert sent[:20] == missed[fid][:20], hex(fid)


def test_cycle_hook_sees_every_cycle() -> None:
    seen: list[tuple[int, tuple[float, ...]]] = []
    res = run_offline(SimConfig(scenario="bump", controller="centralized", duration_s=1.0),
                      on_cycle=lambda k, m, f: seen.append((k, f)))
    assert [k for k, _ in seen] == list(range(50))
    # cycle 30's forces act from t_30 + D_apply
    d = round(DEFAULT_APPLY_DELAY_S * 1e3)
    np.testing.assert_array_equal(res.series["force_N"][20 * 30 + d], seen[30][1])
    np.testing.assert_array_equal(res.series["force_N"][20 * 30 + d - 1], seen[29][1])


def test_blown_up_vehicle_is_a_clear_error() -> None:
    bad = dataclasses.replace(PAPER, m_c_kg=1e-300)
    with pytest.raises(ValueError, match="non-finite plant model"):
        run_offline(SimConfig(scenario="bump", controller="passive", duration_s=0.5, params=bad))


def test_compare_report_has_the_issue_keys() -> None:
    runs = run_compare("bump", duration_s=2.0)
    rep = compare_report(runs)
    for name in ("passive", "centralized", "4wics"):
        c = rep["controllers"][name]
        assert set(c["rms"]) == {"driver", "heave", "pitch", "roll", "lateral", "yaw"}
        for key in ("weighted_rms_driver", "max_travel_m", "max_tire_deflection_m", "band_rms"):
            assert key in c
    red = rep["reduction_vs_passive_percent"]
    assert red["4wics"]["driver"] == pytest.approx(
        (rep["controllers"]["passive"]["rms"]["driver"] - rep["controllers"]["4wics"]["rms"]
         ["driver"]) / rep["controllers"]["passive"]["rms"]["driver"] * 100.0)
    band = rep["table2"]["band_rms"]["pitch"]["3"]
    assert band["comparison_percent"] == pytest.approx(
        (band["4wics"] - band["traditional"]) / band["traditional"] * 100.0)
    t = rep["targets"]
    assert {"travel_within_limit", "tire_deflection_within_limit", "no_lift_off",
            "bump_recovery_rate"} <= set(t)
    assert all(isinstance(v["pass"], bool) for v in t.values() if isinstance(v, dict))
    assert "lift off even with the passive car" in t["no_lift_off"]["note"]


def test_recorded_measurements_and_bench_numbers() -> None:
    rec = record_measurements(30)
    assert len(rec.measurements) == 30
    assert any(m.wheels[0].sprung_acc_m_s2 != 0.0 for m in rec.measurements)
    r = run_bench(40, parallel=True, runner_repeats=0, codec_rounds=1)
    for key in ("center_us", "local_us", "locals_sequential_us", "locals_parallel_us",
                "centralized_us", "center_p99_us", "locals_parallel_p99_us",
                "ratio_4wics_to_centralized", "ratio_4wics_sequential_to_centralized"):
        assert r[key] is not None and r[key] > 0.0, key
    assert r["ratio_4wics_to_centralized"] == pytest.approx(
        (r["center_us"] + r["locals_parallel_us"]) / r["centralized_us"])
    assert r["locals_ideal_parallel_us"] <= r["locals_sequential_us"] * 1.5
    assert r["center_us"] < 50_000  # very loose: a cycle is 20 ms
    assert r["targets"]["runner_60s_at_100x_real_time"]["pass"] is None  # not measured here
    assert r["targets"]["sim_process_60s_within_1.5s"]["pass"] is None
    assert r["targets"]["sweep_200_within_60s"]["pass"] is None
    assert r["sim_process_60s_c_road_4wics_wall_s"] is None and "sweep_200" not in r
    assert r["build"]["build"] in ("pure", "compiled", "mixed")
    assert sorted(r["build"]["pure"] + r["build"]["compiled"]) == sorted(HOT_MODULES)
    c = r["codec"]  # the codec figures: every DBC message, both engines
    assert set(c["messages"]) == set(message_names())
    assert c["plan_us"] > 0.0 and c["cantools_us"] > 0.0
    assert c["ratio"] == pytest.approx(c["plan_us"] / c["cantools_us"])
    assert c["ratio"] < 1.0  # very loose: the plan is the faster engine
    assert isinstance(r["targets"]["codec_frame_3us_and_0.3x_cantools"]["pass"], bool)


def test_locals_only_ablation_zeroes_the_center_targets() -> None:
    """``locals-only`` runs the same ECUs, its center sending zero targets: different forces
    from 4WICS with the same calibration, and every target frame on the bus is zero."""
    from firmware_py.comm.codec import Decoder, get_database

    tz = get_database().spec("CenterTargetsZ").frame_id
    dec = Decoder()
    targets: list[float] = []

    def seen(t_ns: int, sender: str, fid: int, data: bytes) -> None:
        if fid == tz:
            d = dec.decode(fid, data)
            targets.extend(float(d.signals[f"AccZ_{w}"]) for w in ("FR", "FL", "RR", "RL"))

    cfg = dict(scenario="bump", duration_s=1.5)
    a = run_offline(SimConfig(controller="4wics", **cfg))
    b = run_offline(SimConfig(controller="locals-only", **cfg), on_frame=seen)
    assert not np.allclose(a.series["force_N"], b.series["force_N"])
    assert b.calibration_version == a.calibration_version
    assert len(targets) == 4 * 75 and not any(targets)
    assert b.controller_stats["center_targets"] is False
    assert b.controller_stats["center_rounds"] == 75


def test_center_bounds_act_and_their_clipped_fraction_is_reported() -> None:
    res = run_offline(SimConfig(scenario="bump", controller="4wics", duration_s=2.0))
    clip = result_metrics(res)["center_clipped_fraction"]
    assert set(clip) == {"heave", "pitch", "roll", "lateral", "yaw"}
    assert all(0.0 <= v <= 1.0 for v in clip.values())
    assert max(clip.values()) > 0.0  # the bump exceeds the running 3-sigma bounds


def test_wheel_sensors_carry_the_corner_lateral_acceleration() -> None:
    """Per-corner lateral = body lateral + yaw acceleration x corner position (Eqs. 28-31),
    with ideal sensors (each sensor's noise is its own)."""
    seen = []
    run_offline(SimConfig(scenario="c-road", controller="passive", duration_s=1.0,
                          sensor_noise=False),
                on_cycle=lambda k, m, f: seen.append(m))
    m = seen[-1]
    x = PAPER.corner_long_m
    for i in range(4):
        want = m.body.acc_y_m_s2 + x[i] * m.body.yaw_acc_rad_s2
        assert m.wheels[i].sprung_acc_y_m_s2 == pytest.approx(want, abs=1e-9)
    assert m.wheels[0].sprung_acc_y_m_s2 != m.wheels[2].sprung_acc_y_m_s2


def test_preview_sensor_look_ahead_samples_the_road_ahead() -> None:
    from plant_sim.loop import RoadInputs
    from plant_sim.roads import make_road

    road = make_road("c-road", duration_s=1.0, seed=3, params=PAPER)
    base = RoadInputs(road, 0.001, 10, 20)
    ahead = RoadInputs(road, 0.001, 10, 20, preview_ahead_s=0.1)
    t = np.arange(10) * 0.02
    assert np.allclose(ahead.preview[:, :2], road.heights(t + 0.1)[:, :2])
    assert np.allclose(base.preview[:, :2], road.heights(t)[:, :2])
    assert np.array_equal(ahead.z_m, base.z_m)  # the plant's road is unchanged


ZERO_WHEEL = WheelSensors(0.0, 0.0, 0.0, 0.0)
ZERO_BODY = BodySensors(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
DT_NS = 20_000_000


def test_hierarchical_zero_input_gives_zero_output_and_resets() -> None:
    ctrl = HierarchicalController(load_calibration(default_calibration_path("4wics")), 60 / 3.6)
    zero = VehicleMeasurements((ZERO_WHEEL,) * 4, ZERO_BODY, RoadPreview(0.0, 0.0, 0.0, 0.0))
    for k in range(20):
        assert ctrl.update(zero, k * DT_NS) == (0.0,) * 4
    bumpy = VehicleMeasurements((ZERO_WHEEL,) * 4, ZERO_BODY, RoadPreview(0.05, 0.05, 0.0, 0.0))
    moved = [ctrl.update(bumpy, (20 + k) * DT_NS) for k in range(10)]
    assert any(f != 0.0 for out in moved for f in out)
    ctrl.reset()
    assert ctrl.reports == (None,) * 4
    assert ctrl.update(zero, 0) == (0.0,) * 4


def test_hierarchical_refuses_a_centralized_calibration() -> None:
    with pytest.raises(ValueError, match="4wics"):
        HierarchicalController(load_calibration(default_calibration_path("centralized")), 10.0)
