"""The runner core on logical execution time: which cycle a frame belongs to, the instant
of cycle 0, late frames dropped as counted misses (by their receive stamps), give-ups by
the wall clock, after the lockstep wait and from a run's record (replay)."""

from __future__ import annotations

import time
from typing import Any

import can
import numpy as np
import pytest

from firmware_py.calibration import default_calibration_path, load_calibration
from firmware_py.comm.codec import Decoded, Decoder, Encoder
from firmware_py.comm.let import let_table
from firmware_py.ecu import LocalEcu
from hil.runtime.ecu_runner import (
    CycleSync,
    EcuRunner,
    FrameIO,
    MissRecord,
    latest_cycle,
    nearest_cycle,
)

MS = 1_000_000
T = 20 * MS
REL = {"BodyPreview": 0, "WheelSensor_FR": 2 * MS}


class _Recorder(can.BusABC):
    def __init__(self) -> None:
        self.sent: list[can.Message] = []
        super().__init__(channel="let-test")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        time.sleep(timeout or 0.0)
        return None, False


def test_cycle_helpers_and_the_lower_envelope_of_cycle_zero() -> None:
    assert nearest_cycle(3, 18) == 19 and nearest_cycle(15, 17) == 15
    assert latest_cycle(5, 20) == 5 and latest_cycle(4, 20) == 20
    sync = CycleSync(T, REL, realtime=True)
    base = 1_000_000 * MS
    assert sync.cycle("WheelSensor_FR", 3, None, base + 3 * T + 2 * MS + 400_000) == 3
    assert sync.t0_ns == base + 400_000  # delay of the first frame: an upper bound
    # a less delayed frame lowers it; a later cycle across the index wrap (16 + 2)
    assert sync.cycle("BodyPreview", 4, None, base + 4 * T + 100_000) == 4
    assert sync.t0_ns == base + 100_000
    assert sync.cycle("BodyPreview", 2, None, base + 18 * T + 300_000) == 18
    assert sync.cycle("WheelSensor_FR", 1, None, base + 18 * T + 5 * MS) == 17  # late
    assert sync.t0_ns == base + 100_000
    assert sync.cycle("BodyPreview", 9, 1_000_009, base + 18 * T) == 1_000_009  # CycleCount
    lock = CycleSync(T, REL, realtime=False)
    assert [lock.cycle("BodyPreview", k % 16, None, 0) for k in range(20)] == list(range(20))
    assert lock.cycle("WheelSensor_FR", 3, None, 0) == 19  # an older one: nearest
    assert lock.t0_ns is None


class _Rig:
    """A local ECU behind the runner on a recorder bus; frames of cycle k stamped at
    ``t0 + k T + offset``."""

    def __init__(self, **runner: Any) -> None:
        cal = load_calibration(default_calibration_path("4wics"))
        self.ecu = LocalEcu("FR", cal)
        self.bus = _Recorder()
        self.io = FrameIO("local_fr", self.bus, ("LOCAL_FR",), self.ecu.rx_messages)
        self.runner = EcuRunner(self.ecu, self.io, T, let=let_table(T, cal.apply_delay_ns),
                                **runner)
        self.runner.status.due()  # the first status is the run loop's
        self.center, self.wheel = Encoder("CENTER"), Encoder("WHEEL_FR")
        self.dec = Decoder()
        self.t0 = time.time_ns() - 100 * T  # the road started 2 s ago

    def frames(self, k: int) -> dict[str, Decoded]:
        z = {f"AccZ_{w}": 0.1 * k for w in ("FR", "FL", "RR", "RL")}
        y = {f"AccY_{w}": 0.0 for w in ("FR", "FL", "RR", "RL")}
        s = {"SprungAcc": 0.2, "UnsprungAcc": 0.0, "SuspDefl": 0.0, "SuspDeflRate": 0.0,
             "SprungAccY": 0.0}
        out = {}
        for enc, name, sig in ((self.center, "CenterTargetsZ", z), (self.center,
                               "CenterTargetsY", y), (self.wheel, "WheelSensor_FR", s)):
            cyc = {"CycleIndex": k % 16, **({"CycleCount": k} if enc is self.wheel else {})}
            out[name] = self.dec.decode(*enc.encode(name, {**sig, **cyc}))
        return out

    def feed(self, d: Decoded, k: int, offset_ns: int) -> None:
        self.runner.on_frame(d, (self.t0 + k * T + offset_ns) / 1e9)

    def commands(self) -> list[dict[str, Any]]:
        dec = Decoder()
        out = []
        for m in self.bus.sent:
            d = dec.decode(m.arbitration_id, bytes(m.data))
            if d.name == "LocalCmd_FR":
                out.append(dict(d.signals))
        return out


def test_realtime_drops_a_late_frame_and_gives_the_cycle_up_at_its_instant() -> None:
    rig = _Rig(lockstep=False)
    for k in range(6):
        f = rig.frames(k)
        if k == 3:  # the target comes 0.5 ms after the give-up instant (t_k + 6 ms)
            rig.feed(f["CenterTargetsY"], k, 400_000)
            rig.feed(f["WheelSensor_FR"], k, 1 * MS + 200_000)
            rig.feed(f["CenterTargetsZ"], k, 6 * MS + 500_000)
            continue
        rig.feed(f["CenterTargetsZ"], k, 300_000)
        rig.feed(f["CenterTargetsY"], k, 400_000)
        rig.feed(f["WheelSensor_FR"], k, 1 * MS + 200_000)
    cmds = rig.commands()
    assert [c["CycleIndex"] for c in cmds] == [0, 1, 2, 3, 4, 5]
    let = rig.runner.let_stats()
    assert let["give_up_ms"]["CenterTargetsZ"] == 6.0 and let["give_up_ms"]["WheelStatus_FR"] == 20
    miss = let["misses"]
    assert [(m["cycle"], m["frame"]) for m in miss] == [(3, "CenterTargetsZ")]
    # lateness after the instant, less the least delay seen (the sensor frames' 0.2 ms:
    # the lower envelope that places cycle 0)
    assert miss[0]["lateness_ms"] == pytest.approx(0.3, abs=1e-3)  # float epoch stamps
    assert let["late_frames"] == 1 and let["inputs_given_up"] == 1
    # cycle 3 ran with cycle 2's target, held (ACTIVE: it is still fresh)
    assert cmds[3]["Mode"] == 0


def test_realtime_give_up_by_the_wall_clock() -> None:
    rig = _Rig(lockstep=False)
    rig.t0 = time.time_ns() - 3 * MS  # cycle 0 began 3 ms ago
    f = rig.frames(0)
    rig.feed(f["WheelSensor_FR"], 0, 2 * MS)
    assert rig.ecu.waiting and rig.commands() == []
    assert 0 < rig.runner.timeout_s() <= 0.0075  # until t_0 + 9 ms (1 ms after 2 ms)
    time.sleep(rig.runner.timeout_s() + 0.001)
    rig.runner.poll()
    assert [c["CycleIndex"] for c in rig.commands()] == [0]
    assert {(m["cycle"], m["frame"]) for m in rig.runner.let_stats()["misses"]} == {
        (0, "CenterTargetsZ"), (0, "CenterTargetsY")}


def test_lockstep_gives_up_after_the_wall_wait_and_replay_drops_the_recorded_misses() -> None:
    rig = _Rig(lockstep=True, lockstep_wait_s=0.01)
    f = rig.frames(0)
    rig.runner.on_frame(f["WheelSensor_FR"])
    rig.runner.poll()
    assert rig.commands() == []  # not yet: the wait is wall time
    time.sleep(0.02)
    rig.runner.poll()
    assert [c["CycleIndex"] for c in rig.commands()] == [0]
    # replay with a record: the recorded frame is dropped, the rest is stepped in order
    rep = _Rig(lockstep=False, replay=True, drops={(1, "CenterTargetsZ")})
    for k in range(3):
        for d in rep.frames(k).values():
            rep.runner.feed(d, rep.t0 + k * T + MS)
    rep.runner.finish()
    assert [c["CycleIndex"] for c in rep.commands()] == [0, 1, 2]
    assert rep.runner.misses.late_frames == 1


def test_miss_record_merges_a_give_up_with_the_late_frame_and_is_bounded(
        monkeypatch: pytest.MonkeyPatch) -> None:
    rec = MissRecord()
    rec.missing(4, "CenterTargetsZ")
    rec.late(4, "CenterTargetsZ", 1_500_000)
    rec.missing(5, "WheelSensor_FR")
    assert rec.as_list() == [
        {"cycle": 4, "frame": "CenterTargetsZ", "lateness_ms": 1.5},
        {"cycle": 5, "frame": "WheelSensor_FR", "lateness_ms": None}]
    monkeypatch.setattr("hil.runtime.ecu_runner.MAX_MISS_RECORDS", 2)
    rec.missing(6, "WheelSensor_FR")
    assert rec.as_dict()["count"] == 3 and rec.as_dict()["not_recorded"] == 1


def test_log_cycles_from_cycle_zero_survive_a_node_that_missed_its_first_turns() -> None:
    from hil.analysis.let import frame_cycles

    t0 = 5 * T + 300_000  # cycle 0's instant in the log's clock
    # a node whose first frame is of cycle 17 (index 1), then 18, a late 19 (12 ms), 21
    ks = [17, 18, 19, 21]
    index = np.array([k % 16 for k in ks])
    times = np.array([t0 + k * T + off for k, off in zip(ks, (2 * MS, 2 * MS, 12 * MS,
                                                            2 * MS), strict=True)])
    assert frame_cycles(index, times, T, t0).tolist() == ks
    assert frame_cycles(index, times, T).tolist()[0] == 1  # without t0: its index
    assert frame_cycles(index, times, None).tolist() == [1, 2, 3, 5]  # lockstep order
