"""The portable frame layer (``firmware_py/frame_core.py``, what MicroPython runs): the
CPython twin reproduces the local's golden file byte for byte, and every decode
verdict, the MAC and freshness checks, and the refusals to encode."""

from __future__ import annotations

import math

import pytest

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


@pytest.mark.parametrize("name", ("local_fr", "local_fl", "local_rr", "local_rl"))
def test_portable_twin_reproduces_the_golden_file(name: str) -> None:
    node = cpython_twin(name, KEYS)
    steps = list(read_golden(GOLDEN_DIR / f"{name}.jsonl"))
    bad = [i for i, (t_ns, ins, outs, _tx) in enumerate(steps) if node.step(ins, t_ns) != outs]
    assert len(steps) >= 2000 and bad == [], bad[:5]
    assert node.encode_errors == 0


def test_status_fault_bits_and_encode_errors_are_counted() -> None:
    node = cpython_twin("local_fr", KEYS)
    core = node.core
    assert frame_core.local_faults(node, 0) == 0b111  # nothing received yet: all stale
    core.limited = True
    node.bad_ns = 0
    assert frame_core.local_faults(node, 10) == 0b11111
    assert frame_core.local_faults(node, node.status_period_ns + 1) == 0b1111  # bit 4 gone
    out: list = []
    node._send([("LocalCmd_FR", {"ForceCmd": math.nan, "CycleIndex": 0})] * 2, out)
    assert out == [] and node.encode_errors == 2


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

    def bad(status: str) -> dict:
        return {"name": "WheelSensor_FR", "ok": False, "counter": None, "signals": {},
                "status": status}

    assert codec.decode(fid, data[:-1]) == bad(frame_core.BAD_DLC)
    flipped = bytes([data[0] ^ 1]) + data[1:]
    assert codec.decode(fid, flipped) == bad(frame_core.BAD_CRC)
    mac = bytearray(data)
    mac[12] ^= 1  # a MAC bit, the CRC made valid again
    mac[0] = rt.e2e_crc(get_database().spec(fid).plan, mac)
    assert codec.decode(fid, bytes(mac)) == bad(frame_core.BAD_MAC)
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


def test_local_core_edges() -> None:
    from firmware_py.local_core import ACTIVE, DECAY, HOLD, PASSIVE, GateCore, Health, LawCore

    law = LawCore(((0.0,) * 6,), (0.0,) * 6, 1, 1e6, 0.5, 100.0)
    with pytest.raises(ValueError, match="^local layer input is not finite$"):
        law.update(0.0, math.inf, 0.0, 0.0, 0.0)
    law.update(1.0, 0.0, 0.0, 0.0, 0.0)  # the first round: no error yet
    assert law.update(0.0, 0.0, 0.0, 0.0, 0.0) == (100.0, 1.0)  # compensation at +limit
    law.update(0.0, 5.0, 0.0, 0.0, 0.0)  # (target, sprung acc, ...): acc above the target
    assert law.compensation_N == -100.0  # and at -limit
    g = GateCore(100, 200, False, 50.0, 1e12, 20)
    assert g.mode == ACTIVE and g.force_N == 0.0 and g.last_ns is None
    assert [g.envelope(t) for t in (0, 100, 101, 150, 200, 300, 301)] == [
        1.0, 1.0, 1.0 - 1 / 200, 0.75, 0.5, 0.0, 0.0]
    assert GateCore(0, 200, True, 50.0, 1.0, 20).envelope(40) == pytest.approx(math.exp(-1))
    assert g.update(True, True, 80.0, 1000) == (ACTIVE, 50.0, True)
    assert g.update(True, True, 10.0, 1000) == (ACTIVE, 50.0, True)  # same instant: dt 0
    with pytest.raises(ValueError, match="time went backwards"):
        g.update(True, True, 0.0, 999)
    assert g.update(False, True, 40.0, 1100) == (HOLD, 40.0, False)  # target lost at 1100
    assert g.update(False, True, 40.0, 1250) == (DECAY, 30.0, False)  # envelope 0.75
    assert g.update(False, True, -40.0, 1260) == (DECAY, 0.0, False)  # never past zero
    assert g.update(False, True, 40.0, 1400) == (PASSIVE, 0.0, False)
    assert (g.mode, g.force_N) == (PASSIVE, 0.0)
    assert g.update(True, False, 40.0, 1500) == (PASSIVE, 0.0, False)  # sensor invalid
    h = Health(100, 2)
    assert (h.last_good, h.last_good_ns, h.consecutive_bad, h.value("x")) == (None, None, 0, 0.0)
    h.update({"ok": True, "signals": {"x": 2}}, 0)
    assert h.valid(100) and not h.valid(101) and h.value("x") == 2.0
    h.update({"ok": False}, 10)
    assert h.valid(20) and h.consecutive_bad == 1
    h.update({"ok": False}, 20)
    assert not h.valid(30) and h.consecutive_bad == 2
    h.update({"ok": True, "signals": {"x": 3}}, 30)
    assert h.consecutive_bad == 0 and h.valid(30)
    h.reset()
    assert (h.last_good, h.last_good_ns, h.consecutive_bad) == (None, None, 0)


@pytest.mark.parametrize(("values", "finite"), [
    ({"a": 1.0, "b": 2, "c": -3.5}, True),
    ({"a": 1e308, "b": 1e308}, True),  # finite values whose sum overflows
    ({"a": 1.0, "b": math.nan}, False),
    ({"a": math.inf, "b": 1.0}, False),
    ({"a": math.inf, "b": -math.inf}, False),
    ({"a": 1e308, "b": 1e308, "c": -math.inf}, False),
    ({}, True),
])
def test_finite_signals_judges_every_value(values: dict[str, float], finite: bool) -> None:
    from firmware_py.local_core import finite_signals

    assert finite_signals(values) is finite
    assert finite_signals(values) == all(math.isfinite(v) for v in values.values())
