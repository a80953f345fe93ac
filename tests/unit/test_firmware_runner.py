"""The ECU runner over a python-can virtual bus: same command bytes as the ECU driven
directly; the bundle's startup listen for a twin sender, and the manifest check of a bundle."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import can
import pytest

from firmware_py.calibration import default_calibration_path, load_calibration
from firmware_py.comm.codec import Decoder, Encoder, get_database
from firmware_py.comm.keys import development_keys
from firmware_py.ecu import LocalEcu
from hil.deploy.build import build_bundle
from hil.deploy.manifest import BundleError, verify
from hil.deploy.runner import StartupRefusedError, bus_owner_check, listen_time_s
from hil.runtime.ecu_runner import EcuRunner, FrameIO

SENSOR = {"SprungAcc": 1.5, "UnsprungAcc": -3.0, "SuspDefl": 0.01, "SuspDeflRate": 0.2,
          "SprungAccY": 0.1}


def _frames(k: int) -> list[can.Message]:
    wheel, center = Encoder("WHEEL_FR"), Encoder("CENTER")
    out = []
    for i in range(k):
        for enc, name, sig in (
                (center, "CenterTargetsZ", {"AccZ_FR": 0.5, "AccZ_FL": 0.0, "AccZ_RR": 0.0,
                                            "AccZ_RL": 0.0, "CycleIndex": i % 16}),
                (center, "CenterTargetsY", {"AccY_FR": 0.1, "AccY_FL": 0.0, "AccY_RR": 0.0,
                                            "AccY_RL": 0.0, "CycleIndex": i % 16}),
                (wheel, "WheelSensor_FR", {**SENSOR, "CycleIndex": i % 16, "CycleCount": i})):
            fid, data = enc.encode(name, sig)
            out.append(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    return out


def test_runner_sends_what_the_ecu_computes_in_lockstep() -> None:
    cal = load_calibration(default_calibration_path("4wics"))
    with can.Bus(interface="virtual", channel="fw-runner") as plant, \
            can.Bus(interface="virtual", channel="fw-runner") as node_bus:
        ecu = LocalEcu("FR", cal)
        io = FrameIO("local_fr", node_bus, ("LOCAL_FR",), ecu.rx_messages)
        runner = EcuRunner(ecu, io, cal.control_period_ns, lockstep=True)
        for msg in _frames(30):
            plant.send(msg)
            r = io.recv(1.0)
            assert r is not None
            runner.on_frame(r[0])
        got: list[Any] = []
        while (m := plant.recv(0.01)) is not None:
            got.append(m)
    cmd_id = get_database().spec("LocalCmd_FR").frame_id
    cmds = [bytes(m.data) for m in got if m.arbitration_id == cmd_id]
    # the same ECU stepped directly at each frame's cycle instant, encoded by the one codec
    ecu, enc, decoder = LocalEcu("FR", cal), Encoder("LOCAL_FR"), Decoder()
    expect = []
    for i, msg in enumerate(_frames(30)):
        d = decoder.decode(msg.arbitration_id, msg.data)
        for name, sig in ecu.step([d], i // 3 * cal.control_period_ns):
            fid, data = enc.encode(name, sig, strict=False)
            if fid == cmd_id:
                expect.append(data)
    assert len(cmds) == 30 and cmds == expect
    # status: at cycles 0 and 25 (every 25 cycles in lockstep)
    status_id = get_database().spec("Status_LOCAL_FR").frame_id
    assert sum(m.arbitration_id == status_id for m in got) == 2
    assert io.rx.good == 90 and io.rx.frames == 90


def test_startup_listen_refuses_a_twin_and_passes_a_quiet_bus() -> None:
    assert listen_time_s("LOCAL_FR") == pytest.approx(1.0)  # 2 x Status_LOCAL_FR's 500 ms
    fid = get_database().spec("LocalCmd_FR").frame_id
    with can.Bus(interface="virtual", channel="fw-listen") as other, \
            can.Bus(interface="virtual", channel="fw-listen") as bus:
        bus_owner_check(bus, "LOCAL_FR", 0.1)  # nothing on the bus: fine
        other.send(can.Message(arbitration_id=fid + 1, data=bytes(8), is_extended_id=False))
        bus_owner_check(bus, "LOCAL_FR", 0.1)  # someone else's id: fine
        other.send(can.Message(arbitration_id=fid, data=bytes(8), is_extended_id=False))
        with pytest.raises(StartupRefusedError, match="another node already sends LocalCmd_FR"):
            bus_owner_check(bus, "LOCAL_FR", 0.5)


def test_manifest_lists_every_part_and_verify_catches_an_extra_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="a bundle needs its keys"):
        build_bundle("center", tmp_path)  # no default key set
    res = build_bundle("center", tmp_path, keys=development_keys())
    m = verify(res.path)
    assert m["keys"]["development"] is True  # the manifest says so
    assert m["node"] == "center" and m["calibration"]["id"].startswith("4wics-")
    with zipfile.ZipFile(res.path) as z:
        names = set(z.namelist())
    assert set(m["parts"]) == names - {"MANIFEST.json"}
    assert not any(n.startswith(("plant_sim/", "design/", "hil/nodes/")) for n in names)
    assert res.size_bytes < 1024 * 1024
    with zipfile.ZipFile(res.path, "a") as z:
        z.writestr("evil.py", "print('hi')\n")
    with pytest.raises(BundleError, match="not in its manifest"):
        verify(res.path)
