"""The portable frame layer (``firmware_py/frame_core.py``, what MicroPython runs): the
CPython twin reproduces the local's golden file byte for byte, and every decode
verdict, the MAC and freshness checks, and the refusals to encode."""

from __future__ import annotations

import math

from firmware_py import frame_core
from firmware_py.comm import plan as rt
from firmware_py.comm.codec import Encoder, get_database
from firmware_py.comm.keys import development_keys
from hil.deploy.mpy_frames import cpython_twin, messages_module, portable_node
from hil.sim.golden import GOLDEN_DIR, read_golden

KEYS = development_keys()


def _codec(state: dict | None = None) -> frame_core.FrameCodec:
    ecu, config = portable_node("local_fr", KEYS)
    ns: dict = {}
    exec(compile(messages_module(ecu), "messages.py", "exec"), ns)  # noqa: S102 - ours
    frames = dict(config["frames"], state=state)
    return frame_core.FrameCodec(ns["MESSAGES"], frames)


def test_portable_twin_reproduces_the_golden_file() -> None:
    node = cpython_twin("local_fr", KEYS)
    steps = list(read_golden(GOLDEN_DIR / "local_fr.jsonl"))
    bad = [i for i, (t_ns, ins, outs, _tx) in enumerate(steps) if node.step(ins, t_ns) != outs]
    assert len(steps) >= 2000 and bad == [], bad[:5]
    assert node.encode_errors == 0


def _wheel_frames() -> tuple[Encoder, dict]:
    enc = Encoder("WHEEL_FR", keys=KEYS.for_nodes(("WHEEL_FR",)))
    enc.auth.freshness.start_trip("WHEEL_FR")
    return enc, {"SprungAcc": 0.5, "UnsprungAcc": 0.0, "SuspDefl": 0.0, "SuspDeflRate": 0.0,
                 "SprungAccY": 0.0}


def test_decode_verdicts_and_freshness() -> None:
    codec = _codec()
    enc, sig = _wheel_frames()
    sync = enc.encode("TripSync_WHEEL_FR", {"TripCounter": 1})
    assert codec.decode(*sync)["status"] == frame_core.OK
    assert codec.freshness.trips["WHEEL_FR"] == 1
    f0 = enc.encode("WheelSensor_FR", {**sig, "CycleIndex": 0, "CycleCount": 0})
    d = codec.decode(*f0)
    assert (d["ok"], d["status"], d["counter"]) == (True, frame_core.OK, 0)
    assert d["signals"]["SprungAcc"] == 0.5 and codec.freshness.latest == 0
    assert codec.decode(*f0)["status"] == frame_core.BAD_MAC  # the same FV again: replay
    fid, data = enc.encode("WheelSensor_FR", {**sig, "CycleIndex": 1, "CycleCount": 1})
    assert codec.decode(fid, data[:-1])["status"] == frame_core.BAD_DLC
    flipped = bytes([data[0] ^ 1]) + data[1:]
    assert codec.decode(fid, flipped)["status"] == frame_core.BAD_CRC
    mac = bytearray(data)
    mac[12] ^= 1  # a MAC bit, the CRC made valid again
    mac[0] = rt.e2e_crc(get_database().spec(fid).plan, mac)
    assert codec.decode(fid, bytes(mac))["status"] == frame_core.BAD_MAC
    assert codec.decode(fid, data)["status"] == frame_core.OK  # the bad ones changed nothing
    for _ in range(3):
        enc.counters.advance("WheelSensor_FR")
    f3 = enc.encode("WheelSensor_FR", {**sig, "CycleIndex": 2, "CycleCount": 2})
    assert codec.decode(*f3)["status"] == frame_core.SKIPPED and codec.freshness.latest == 2
    # a frame without MAC checks for this node decodes by the codec alone
    st = Encoder("WHEEL_FR").encode("WheelStatus_FR", {
        "CmdCounter": 0, "AppliedForce": 1.0, "Faults": 0, "CycleIndex": 0, "MacRejects": 0,
        "CmdRejects": 0, "LimitedCmds": 0, "SpoofedSensor": 0})
    assert codec.decode(*st)["status"] == frame_core.OK
    assert codec.decode(*st)["status"] == frame_core.REPEATED
    wide = bytearray(st[1])
    wide[2], wide[3] = 0xFF, 0x7F  # AppliedForce +6553.4 N: beyond the DBC's 6000
    wide[0] = rt.e2e_crc(get_database().spec(st[0]).plan, wide)
    d = codec.decode(st[0], bytes(wide))
    assert d["status"] == frame_core.OUT_OF_RANGE and not d["ok"]


def test_encode_refuses_nan_no_freshness_and_the_end_of_the_trip() -> None:
    codec = _codec()
    cmd = {"ForceCmd": 10.0, "TargetCounter": 0, "SensorCounter": 0, "Mode": 0,
           "CycleIndex": 0}
    assert codec.encode("LocalCmd_FR", cmd) is None  # no trip of WHEEL_FR yet: no FV
    assert codec.tx_next.get("LocalCmd_FR", 0) == 0  # its alive counter was not used
    codec.freshness.trips["WHEEL_FR"] = 1
    fid, data = codec.encode("LocalCmd_FR", cmd)  # type: ignore[misc]
    assert len(data) == 12 and codec.tx_next["LocalCmd_FR"] == 1
    assert codec.encode("LocalCmd_FR", {**cmd, "ForceCmd": math.nan}) is None
    codec.freshness.observe(0)
    assert codec.encode("LocalCmd_FR", {**cmd, "CycleIndex": 15}) is None  # cycle -1
    report = {"TargetCounter": 0, "ActualAccZ": 0.0, "ActualAccY": 0.0, "TrackingError": 0.0,
              "CycleIndex": 0}
    assert codec.encode("LocalReport_FR", report) is not None  # no MAC, no FV needed
    # the state is restored at power-on: a frame at or below the stored bound fails
    codec.freshness.accept(0x90, codec.auth.entries[0x90], (1, 7))
    again = _codec(codec.freshness.state())
    enc, sig = _wheel_frames()
    f = enc.encode("WheelSensor_FR", {**sig, "CycleIndex": 8, "CycleCount": 8})
    assert again.decode(*f)["status"] == frame_core.BAD_MAC
    far = enc.encode("WheelSensor_FR", {**sig, "CycleIndex": 0, "CycleCount": 40})
    assert again.decode(*far)["ok"]
