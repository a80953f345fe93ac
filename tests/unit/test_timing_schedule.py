"""The schedule: LET windows from the DBC as slots, plant send offsets, slot check."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_py.comm.let import LetTable
from firmware_py.signals import WHEELS
from hil.analysis.slots import phase_ns, slot_report
from hil.can.schedule import HOP_BUDGET_MS, control_period_ms, schedule_table, send_offsets_ns
from hil.runtime.config import RunConfig

MS = 1_000_000


def test_slots_are_the_let_windows_of_the_dbc() -> None:
    t = schedule_table()  # the shipped D_apply: 7 ms
    assert control_period_ms() == 20 and HOP_BUDGET_MS == 1.0
    assert t["BodyPreview"].timed and t["BodyImu1"].timed
    # the center gives its preview up one hop before the locals give its targets up
    assert (t["BodyPreview"].start_ms, t["BodyPreview"].end_ms) == (0.0, 5.0)
    assert t["CenterTargetsZ"].trigger == ("BodyPreview",)
    assert (t["CenterTargetsZ"].start_ms, t["CenterTargetsZ"].end_ms) == (0.0, 6.0)
    for w in WHEELS:
        assert t[f"WheelSensor_{w}"].timed  # released 1 ms after the instant: the center first
        assert (t[f"WheelSensor_{w}"].start_ms, t[f"WheelSensor_{w}"].end_ms) == (1.0, 6.0)
        cmd = t[f"LocalCmd_{w}"]
        assert set(cmd.trigger) == {f"WheelSensor_{w}", "CenterTargetsZ", "CenterTargetsY"}
        assert (cmd.start_ms, cmd.end_ms) == (1.0, 7.0)  # applied at t_k + D_apply
        # feedback for the next cycle: given up when it starts
        assert (t[f"LocalReport_{w}"].start_ms, t[f"LocalReport_{w}"].end_ms) == (1.0, 20.0)
        assert (t[f"WheelStatus_{w}"].start_ms, t[f"WheelStatus_{w}"].end_ms) == (1.0, 20.0)
        assert set(t[f"WheelStatus_{w}"].trigger) == {f"LocalCmd_{w}", f"CentralCmd_{w}"}
        assert (t[f"CentralCmd_{w}"].start_ms, t[f"CentralCmd_{w}"].end_ms) == (1.0, 7.0)
    assert not any(n.startswith("Status_") for n in t)  # 500 ms heartbeats have no slot
    burst = schedule_table(schedule="burst", apply_delay_ns=14 * MS)
    assert (burst["WheelSensor_FR"].start_ms, burst["WheelSensor_FR"].end_ms) == (0.0, 13.0)
    assert (burst["LocalCmd_FR"].start_ms, burst["LocalCmd_FR"].end_ms) == (0.0, 14.0)


def test_let_table_gives_each_receiver_its_instants() -> None:
    let = LetTable(20 * MS, 10 * MS)
    assert let.input_give_up_ns("LOCAL_FR") == 9 * MS
    assert let.give_up_ns("WHEEL_FR", "LocalCmd_FR") == 10 * MS  # the actuator: D_apply
    assert let.give_up_ns("CENTER", "BodyPreview") == 8 * MS
    assert let.give_up_ns("CENTER", "LocalReport_RL") == 20 * MS  # feedback
    assert let.give_up_ns("CENTRAL", "BodyImu2") == 9 * MS
    assert let.give_up_ns("CENTER", "WheelSensor_FR") is None  # not its input
    let.check()
    with pytest.raises(ValueError, match="leaves no window for"):
        LetTable(20 * MS, 2 * MS).check()
    zero = LetTable(20 * MS, 0)  # the offline zero-delay car: nothing is late
    assert zero.input_give_up_ns("LOCAL_FR") == 0
    with pytest.raises(ValueError, match="D_apply must be in"):
        LetTable(20 * MS, 21 * MS)


def test_plant_send_offsets_by_schedule() -> None:
    names = ["BodyPreview", "WheelSensor_FR", "BodyImu2"]
    tt = send_offsets_ns(names, "time-triggered")
    assert tt == {"BodyPreview": 0, "WheelSensor_FR": 1 * MS, "BodyImu2": 0}
    assert set(send_offsets_ns(names, "burst").values()) == {0}
    with pytest.raises(ValueError, match="unknown schedule"):
        send_offsets_ns(names, "round-robin")
    with pytest.raises(ValueError, match="unknown schedule"):
        RunConfig(schedule="round-robin")


def test_phase_from_the_least_delayed_reference_frame() -> None:
    period = 20 * MS
    k = np.arange(50)
    t = 5_000 * MS + 7 * MS + k * period + 300_000  # instants at +7 ms, frames 0.3 ms late
    t[10] -= 200_000  # one frame only 0.1 ms late: the best estimate
    assert phase_ns(t, period) == 5_000 * MS + 7 * MS + 100_000
    assert phase_ns(np.zeros(0, dtype=np.int64), period) is None


def test_slot_check_counts_frames_outside_their_slot() -> None:
    period = 20 * MS
    k = np.arange(100, dtype=np.int64)
    base = 1_000 * MS + k * period
    cmd = base + 2 * MS + 500_000  # in [1, 7) ms
    cmd[[3, 40]] += 8 * MS  # 10.5 ms: after t_k + D_apply, late
    sensors = base + 2 * MS + 100_000
    sensors[7] -= 2 * MS  # 0.1 ms: before its slot (less the tolerance)
    rep = slot_report({"BodyPreview": base + 50_000, "WheelSensor_FR": sensors,
                       "LocalCmd_FR": cmd})
    s = rep["slots"]
    assert s["LocalCmd_FR"]["frames"] == 100
    assert (s["LocalCmd_FR"]["late"], s["LocalCmd_FR"]["early"]) == (2, 0)
    assert (s["WheelSensor_FR"]["early"], s["WheelSensor_FR"]["late"]) == (1, 0)
    assert s["BodyPreview"]["misses"] == 0
    assert s["LocalCmd_FR"]["offset_ms"]["p50"] == pytest.approx(2.45, abs=1e-6)
    assert s["CenterTargetsZ"]["frames"] == 0
    assert rep["total_misses"] == 3
    assert "no BodyPreview" in slot_report({"LocalCmd_FR": cmd})["note"]


def test_slot_check_follows_a_clock_drift() -> None:
    period = 20 * MS
    k = np.arange(500, dtype=np.int64)
    drift = 20e-6  # 20 ppm: 0.2 ms over 10 s
    base = 1_000 * MS + np.round(k * period * (1 + drift)).astype(np.int64)
    sensors = base + 2 * MS + 50_000
    rep = slot_report({"BodyPreview": base + 100_000, "WheelSensor_FR": sensors})
    assert rep["drift_ppm"] == pytest.approx(20.0, abs=1.0)
    assert rep["slots"]["WheelSensor_FR"]["misses"] == 0
    assert rep["slots"]["WheelSensor_FR"]["offset_ms"]["max"] < 2.0 + 0.01
