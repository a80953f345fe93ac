"""Timing analysis recovers known periods, jitter, losses, CRC errors, bus load and node data.

Every expected value is computed here from the construction parameters of the
synthetic frame sequence, not taken from the analysis code.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from firmware_py.comm import codec
from hil.analysis.timing import TimingConfig, analyze, analyze_file
from hil.mcap_log import McapCanWriter, RawFrame

T0 = 1_765_000_000 * 10**9
MS = 1_000_000  # ns


def frame(name: str, counter: int, t_ns: int, channel: str = "chassis", **signals: float
          ) -> RawFrame:
    values = {**codec.example_signals(name, 0.4), **signals, "AliveCounter": counter % 16}
    fid, data = codec.encode(name, values)
    fd = len(data) > 8  # sent as the HIL sends it: CAN FD with bit rate switch
    return RawFrame(t_ns, t_ns, fid, False, len(data), data, channel, is_fd=fd,
                    bitrate_switch=fd)


def corrupt(fr: RawFrame) -> RawFrame:
    """Same frame with one payload bit flipped (the CRC no longer matches)."""
    data = bytearray(fr.data)
    data[5] ^= 0x10
    return RawFrame(fr.log_time_ns, fr.publish_time_ns, fr.arbitration_id, False, fr.dlc,
                    bytes(data), fr.channel)


def test_periods_jitter_losses_and_errors_are_recovered() -> None:
    period = 20 * MS
    rng = np.random.default_rng(7)
    jitter = rng.integers(0, 2 * MS, size=200)
    dropped = {10, *range(50, 70), 120, 121}  # 23 frames in 3 runs; the 20-run wraps
    crc_bad = {30, 31}
    short = {90}
    late = {150: 12 * MS}
    frames = []
    for k in range(200):
        if k in dropped:
            continue
        t = T0 + k * period + int(jitter[k]) + late.get(k, 0)
        fr = frame("WheelSensor_FR", k, t)
        if k in crc_bad:
            fr = corrupt(fr)
        if k in short:
            fr = RawFrame(t, t, fr.arbitration_id, False, 6, fr.data[:6], fr.channel)
        frames.append(fr)
        if k == 100:  # the sender repeats a frame 1 ms later (same counter)
            frames.append(frame("WheelSensor_FR", k, t + MS))
    rep = analyze(frames)
    m = rep["messages"]["WheelSensor_FR"]

    times = np.array(sorted(f.log_time_ns for f in frames))
    dt_ms = np.diff(times) / 1e6
    assert m["count"] == 200 - len(dropped) + 1
    assert m["nominal_period_ms"] == 20.0
    assert m["period_ms"]["mean"] == pytest.approx(dt_ms.mean())
    assert m["period_ms"]["std"] == pytest.approx(dt_ms.std())
    assert m["period_ms"]["min"] == pytest.approx(dt_ms.min())
    assert m["period_ms"]["max"] == pytest.approx(dt_ms.max())
    jit = np.abs(dt_ms - 20.0)
    assert m["jitter_ms"]["p50"] == pytest.approx(np.percentile(jit, 50))
    assert m["jitter_ms"]["p99"] == pytest.approx(np.percentile(jit, 99))
    assert m["jitter_ms"]["max"] == pytest.approx(jit.max())
    # 3 drop runs + the late frame (32 ms gap at most 34): all over 30 ms.
    assert m["gaps"] == int(np.count_nonzero(dt_ms > 30.0)) == 4
    # a receive deadline 30 ms after each frame, then one per further 20 ms of silence
    late_dt = dt_ms[dt_ms > 30.0]
    assert m["deadline_misses"] == int(np.sum(np.floor((late_dt - 30.0) / 20.0) + 1))
    assert m["deadline_misses"] >= len(dropped)  # every lost frame missed its deadline
    assert m["longest_gap_ms"] == pytest.approx(dt_ms.max())
    assert m["period_ms"]["p50"] == pytest.approx(np.percentile(dt_ms, 50))
    assert m["period_ms"]["p99"] == pytest.approx(np.percentile(dt_ms, 99))
    assert m["lost_frames"] == len(dropped)
    assert m["counter_gaps"] == 3
    assert m["crc_errors"] == len(crc_bad)
    assert m["dlc_errors"] == len(short)
    assert m["counter_repeats"] == 1
    assert m["first_log_time_ns"] == times[0] and m["last_log_time_ns"] == times[-1]
    assert rep["frames_total"] == len(frames)
    assert rep["duration_s"] == pytest.approx((times[-1] - times[0]) / 1e9)


def test_deadline_factor_is_a_parameter() -> None:
    frames = [frame("BodyImu1", k, T0 + k * 20 * MS + (5 * MS if k == 10 else 0))
              for k in range(30)]  # one 25 ms gap
    assert analyze(frames)["messages"]["BodyImu1"]["deadline_misses"] == 0
    strict = analyze(frames, config=TimingConfig(deadline_factor=1.2))
    assert strict["messages"]["BodyImu1"]["deadline_misses"] == 1


def test_bus_load_windows_per_channel() -> None:
    # WheelStatus_FR: a classic 8-byte frame
    frames = [frame("WheelStatus_FR", i, T0 + i * MS) for i in range(1000)]  # 1000 in s 0
    frames += [frame("WheelStatus_FR", i, T0 + 1000 * MS + 2 * i * MS) for i in range(500)]
    frames.append(frame("WheelStatus_FR", 0, T0 + 2500 * MS))  # trailing partial window
    frames += [frame("BodyImu1", i, T0 + 10 * i * MS, channel="body") for i in range(100)]
    bl = analyze(frames)["bus_load"]
    bits = 135  # worst case of an 8-byte 11-bit frame (design notes)
    chassis = bl["channels"]["chassis"]
    assert chassis["series_percent"] == pytest.approx(
        [100 * 1000 * bits / 500_000, 100 * 500 * bits / 500_000], abs=1e-3
    )
    assert chassis["max_percent"] == pytest.approx(27.0, abs=1e-3)
    assert chassis["mean_percent"] == pytest.approx(100 * 1501 * bits / (500_000 * 2.5))
    assert bl["channels"]["body"]["series_percent"][0] == pytest.approx(2.7, abs=1e-3)
    assert bl["busiest_channel"] == "chassis" and bl["max_percent"] == chassis["max_percent"]
    unstuffed = 47 + 64  # 111 bits without stuffing (design notes)
    assert chassis["mean_percent_unstuffed"] == pytest.approx(
        100 * 1501 * unstuffed / (500_000 * 2.5)
    )
    # a 20-byte CAN FD frame (FD by its length): 34 bits at 500 kbit/s and 238 at 2 Mbit/s,
    # worst case
    fd = analyze([frame("WheelSensor_FR", i, T0 + i * MS) for i in range(1000)]
                 + [frame("WheelSensor_FR", 0, T0 + 1000 * MS)])["bus_load"]
    assert fd["channels"]["chassis"]["series_percent"][0] == pytest.approx(
        100 * 1000 * (34 + 238 / 4) / 500_000, abs=1e-3)


def test_node_status_summary() -> None:
    compute = [110, 130, 125, 900, 140, 150, 120, 135, 128, 131]
    misses = [0, 0, 0, 1, 1, 1, 1, 2, 2, 2]
    states = [0, 1, 2, 2, 2, 2, 2, 2, 3, 3]  # INIT READY RUNNING ... SAFE
    faults = [0, 0, 0, 0, 4, 0, 0, 0, 1, 1]
    frames = [
        frame("Status_LOCAL_FR", k, T0 + k * 500 * MS, ComputeTimeUs=compute[k],
              DeadlineMisses=misses[k], State=states[k], Faults=faults[k])
        for k in range(10)
    ]
    node = analyze(frames)["nodes"]["LOCAL_FR"]
    assert node["compute_time_us"]["p50"] == pytest.approx(np.percentile(compute, 50))
    assert node["compute_time_us"]["p99"] == pytest.approx(np.percentile(compute, 99))
    assert node["compute_time_us"]["max"] == 900
    assert node["deadline_misses_last"] == 2
    assert node["states_seen"] == ["INIT", "READY", "RUNNING", "SAFE"]
    assert node["faults_seen"] == [1, 4]
    assert node["faults_or"] == 5


def test_unknown_and_error_frames_are_counted_not_analysed() -> None:
    frames = [frame("BodyImu2", k, T0 + k * 20 * MS) for k in range(10)]
    frames.append(RawFrame(T0 + 5, T0 + 5, 0x7F0, False, 8, bytes(8), "chassis"))
    frames.append(RawFrame(T0 + 6, T0 + 6, 0x7F0, False, 8, bytes(8), "chassis"))
    frames.append(RawFrame(T0 + 7, T0 + 7, 0x18DAF110, True, 8, bytes(8), "chassis"))
    frames.append(RawFrame(T0 + 8, T0 + 8, 0, False, 0, b"", "chassis", is_error_frame=True))
    rep = analyze(frames)
    assert rep["frames_total"] == 14
    assert rep["unknown_frames"] == 3
    assert rep["unknown_ids"] == {"0x7F0": 2, "0x18DAF110": 1}
    assert rep["error_frames"] == 1
    assert set(rep["messages"]) == {"BodyImu2"}
    assert "BodyImu1" in rep["absent_messages"]


def test_a_message_on_two_channels_is_reported_per_channel() -> None:
    frames = [frame("BodyImu1", k, T0 + k * 20 * MS, channel="a") for k in range(10)]
    frames += [frame("BodyImu1", k, T0 + k * 20 * MS + MS, channel="b") for k in range(0, 10, 2)]
    msgs = analyze(frames)["messages"]
    assert msgs["BodyImu1@a"]["count"] == 10 and msgs["BodyImu1@a"]["lost_frames"] == 0
    assert msgs["BodyImu1@b"]["count"] == 5 and msgs["BodyImu1@b"]["lost_frames"] == 4


def test_file_and_iterable_give_the_same_report(tmp_path: Path) -> None:
    frames = [frame("CenterTargetsZ", k, T0 + k * 20 * MS + (k % 3) * 100_000)
              for k in range(50) if k != 20]
    path = tmp_path / "r.mcap"
    with McapCanWriter(path) as w:
        for f in frames:
            w.write_frame(f.arbitration_id, f.data, log_time_ns=f.log_time_ns,
                          channel=f.channel)
    from_file = analyze_file(path).report
    from_list = analyze(frames)
    assert from_file["messages"] == from_list["messages"]
    assert from_file["messages"]["CenterTargetsZ"]["lost_frames"] == 1
    assert from_file["log"]["closed_cleanly"]


def test_empty_input() -> None:
    rep = analyze([])
    assert rep["frames_total"] == 0 and rep["messages"] == {} and rep["duration_s"] == 0.0
