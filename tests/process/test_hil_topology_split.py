"""``fourwics hil --topology split``: five buses, one MCAP with the bus named on each frame."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_py.comm import codec
from hil.can.bus import DEFAULT_UDP_IPV4_GROUP, udp_spec
from hil.can.topology import bus_names, message_buses
from hil.harness.orchestrator import pick_udp_port
from hil.mcap_log import read_frame_arrays

pytestmark = [pytest.mark.process, pytest.mark.slow]


def test_split_lockstep_run_logs_every_bus_into_one_mcap(tmp_path: Path) -> None:
    out = tmp_path / "split"
    bus = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
    res = subprocess.run([sys.executable, "-m", "hil.cli", "hil", "--clock", "lockstep",
                          "--duration", "2", "--topology", "split", "--bus", bus,
                          "--no-plots", "--out", str(out)],
                         capture_output=True, text=True, timeout=150, check=False)
    assert res.returncode == 0, res.stderr
    fa = read_frame_arrays(out / "run.mcap")
    db = codec.get_database()
    where = message_buses()
    per_bus = dict.fromkeys(bus_names(), 0)
    for fid, ci in zip(fa.arbitration_id, fa.channel_index, strict=True):
        name = db.by_id[int(fid)].name
        channel = fa.channels[int(ci)]
        assert channel == where[name], (name, channel)
        per_bus[channel] += 1
    # each corner carries its sensor, command, status frames (100 cycles each at least)
    assert all(n >= 300 for n in per_bus.values()), per_bus
    report = json.loads((out / "report.json").read_text())
    assert set(report["bus_load"]["channels"]) == set(bus_names())
    assert report["config"]["topology"] == "split"
    assert report["targets"]["lost_frames"]["pass"] is True
    # the same controllers over five buses: lockstep still equals the offline run
    assert report["offline"]["max_abs_rms_difference_percent"] < 1.0
    assert report["transport_floor"]["answered"] > 0
