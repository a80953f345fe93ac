"""Our network's CAN FD frames (the 12-byte LocalCmd with a Mac, the 20-byte WheelSensor
with a CycleCount and MACs) read as any DBC: CRCs over every byte, counters, chains and
FD bus load."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_py.comm import codec, e2e
from hil.analysis.network import Network
from hil.analysis.timing import analyze
from hil.mcap_log import RawFrame

MS = 1_000_000
T0 = 1_700_000_000 * 10**9


def test_fd_frames_of_our_network() -> None:
    path = codec.DBC_PATH
    db = codec.get_database(path)
    assert db.spec("LocalCmd_FR").dlc == 12
    rng = np.random.default_rng(0)
    frames, latencies = [], []
    for k in range(300):
        t = T0 + k * 20 * MS
        sig = {**codec.example_signals("WheelSensor_FR", 0.4), "CycleCount": k,
               "AliveCounter": k % 16}
        fid, data = codec.encode("WheelSensor_FR", sig, db=db)
        frames.append(RawFrame(t, t, fid, False, 20, data, "chassis", is_fd=True,
                               bitrate_switch=True))
        lat = 3 * MS + int(rng.integers(0, 500_000))
        cmd = {**codec.example_signals("LocalCmd_FR", 0.4), "AliveCounter": k % 16,
               "SensorCounter": k % 16, "TargetCounter": 0, "Mac": 0xA5A5A5A5}
        fid, data = codec.encode("LocalCmd_FR", cmd, db=db)
        if k == 77:  # a flipped MAC bit: the E2E CRC covers the MAC bytes
            data = data[:10] + bytes([data[10] ^ 0x10]) + data[11:]
        else:
            latencies.append(lat / 1e3)
        frames.append(RawFrame(t + lat, t + lat, fid, False, 12, data, "chassis", is_fd=True,
                               bitrate_switch=True))
    net = Network.load(path)
    assert net.fourwics
    rep = analyze(frames, networks={None: net})
    sensor, cmd = rep["messages"]["WheelSensor_FR"], rep["messages"]["LocalCmd_FR"]
    assert sensor["crc_errors"] == 0 and sensor["lost_frames"] == 0 and sensor["dlc_errors"] == 0
    assert cmd["crc_errors"] == 1 and cmd["lost_frames"] == 0
    assert e2e.e2e_crc(net.by_name["LocalCmd_FR"].crc.data_id, frames[1].data, 0) == \
        frames[1].data[0]
    chain = rep["chains"]["sensor_to_command"]["FR"]
    assert chain["count"] == 299 and chain["unmatched"] == 0
    assert chain["p99_us"] == pytest.approx(np.percentile(latencies, 99))
    load = rep["bus_load"]["channels"]["chassis"]
    assert load["fd_frames"] == 600 and load["data_bitrate_bps"] == 2_000_000
    # FD frames with BRS, 34 nominal bits at 500 kbit/s each; data bits at 2 Mbit/s: 153
    # for the 12-byte command, 238 for the 20-byte sensor frame
    busy_s = 300 * (34 / 500e3 + 153 / 2e6) + 300 * (34 / 500e3 + 238 / 2e6)
    assert load["mean_percent"] == pytest.approx(100 * busy_s / rep["duration_s"])
