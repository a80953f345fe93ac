"""Event-chain latencies matched by counters, with wrap, stale answers and unmatched frames."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_py.comm import codec
from hil.analysis.chains import match_latest
from hil.analysis.timing import analyze
from hil.mcap_log import RawFrame

T0 = 1_765_000_000 * 10**9
MS = 1_000_000
US = 1_000
P = 20 * MS
K = 100  # cycles: the 4-bit counters wrap six times


def frame(name: str, t_ns: int, **signals: int) -> RawFrame:
    fid, data = codec.encode(name, {**codec.example_signals(name, 0.3), **signals})
    return RawFrame(t_ns, t_ns, fid, False, len(data), data, "chassis")


def build() -> tuple[list[RawFrame], dict[str, dict[str, list[float]]], dict[str, int]]:
    """Frames, the latencies (us) each chain must find and the unmatched target answers
    per wheel, all computed from the schedule."""
    frames: list[RawFrame] = []
    expect: dict[str, dict[str, list[float]]] = {
        c: {w: [] for w in ("FR", "FL")}
        for c in ("target_to_command", "sensor_to_command", "command_to_applied")
    }
    unmatched = {"FR": 0, "FL": 0}
    t_target = 0.5 * MS
    t_sensor = 0.2 * MS
    for k in range(K):
        base = T0 + k * P
        frames.append(frame("CenterTargetsZ", base + int(t_target), AliveCounter=k % 16))
        for w in ("FR", "FL"):
            frames.append(frame(f"WheelSensor_{w}", base + int(t_sensor), AliveCounter=k % 16))
            lat = 3 * MS + (k % 7) * 100 * US + (0 if w == "FR" else 250 * US)
            target = k % 16
            target_lat = lat - t_target
            if k == 40:  # answers the previous cycle's target (stale by one period)
                target = (k - 1) % 16
                target_lat = lat + P - t_target
            if k == 60:  # names a target 11 periods old: outside the 4-period window
                target = (k + 5) % 16
                target_lat = None
            if w == "FL" and k >= 50:  # FL switches to the centralized controller
                counter = (k - 50) % 16
                frames.append(frame("CentralCmd_FL", base + lat, AliveCounter=counter,
                                    SensorCounter=k % 16))
            else:
                counter = k % 16
                frames.append(frame(f"LocalCmd_{w}", base + lat, AliveCounter=counter,
                                    TargetCounter=target, SensorCounter=k % 16))
                if target_lat is None:
                    unmatched[w] += 1
                else:
                    expect["target_to_command"][w].append(target_lat / US)
                expect["sensor_to_command"][w].append((lat - t_sensor) / US)
            applied = 2500 * US + (k % 3) * 50 * US
            frames.append(frame(f"WheelStatus_{w}", base + lat + applied, CmdCounter=counter,
                                AliveCounter=k % 16))
            expect["command_to_applied"][w].append(applied / US)
    frames.sort(key=lambda f: f.log_time_ns)
    return frames, expect, unmatched


def test_chain_latencies_match_the_schedule() -> None:
    frames, expect, unmatched = build()
    chains = analyze(frames)["chains"]
    for chain, wheels in expect.items():
        for w, lat in wheels.items():
            got = chains[chain][w]
            assert got["count"] == len(lat), (chain, w)
            assert got["p50_us"] == pytest.approx(np.percentile(lat, 50)), (chain, w)
            assert got["p99_us"] == pytest.approx(np.percentile(lat, 99)), (chain, w)
            assert got["max_us"] == pytest.approx(max(lat)), (chain, w)
    # The answer at k=60 matched nothing (FL was on the central controller by then).
    for w, n in unmatched.items():
        assert chains["target_to_command"][w]["unmatched"] == n
    assert unmatched == {"FR": 1, "FL": 0}
    # The stale-by-one-period answer at k=40 shows up as the max latency.
    assert chains["target_to_command"]["FR"]["max_us"] == pytest.approx(
        (3 * MS + (40 % 7) * 100 * US + P - 0.5 * MS) / US
    )
    # FL applied LocalCmd for 50 cycles, then CentralCmd for 50.
    assert chains["command_to_applied"]["FL"]["matched_by_source"] == {
        "LocalCmd_FL": 50, "CentralCmd_FL": 50
    }
    assert chains["sensor_to_central_command"]["FL"]["count"] == 50
    assert "FR" not in chains["sensor_to_central_command"]


def test_match_latest_window_and_wrap() -> None:
    src_t = np.array([0, 10, 20, 30, 40], dtype=np.int64)
    src_c = np.array([14, 15, 0, 1, 14], dtype=np.int64)  # counter wraps 15 -> 0
    resp_t = np.array([25, 45, 45, 100], dtype=np.int64)
    resp_c = np.array([0, 14, 15, 1], dtype=np.int64)
    got = match_latest(src_t, src_c, resp_t, resp_c, window_ns=30)
    # 25 -> source 20; 45/14 -> the later 14 at 40 (not 0); 45/15 -> 10 is 35 ago: none;
    # 100/1 -> 30 is 70 ago: none.
    assert got.tolist() == [20, 40, -1, -1]
