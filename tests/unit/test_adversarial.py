"""Adversarial tests: the attack classes of the security review against the wheel and
the local, each with 0 forged frames applied and 0 limit violations.

The legitimate side is the project's own frame-level ECUs (``build_frame_ecu``) and the
HIL plant's wheel path (its ``FrameIO`` and ``WheelEcu``, with its state file). The
attacker is written here, independently of the project's codec: it packs frames with
cantools from the DBC file, computes the E2E CRC bit by bit and the MAC with the
standard library's ``hmac`` (what anyone with the public DBC and README can do), and it
reads and records everything on the bus. Each class also runs a control where the same
attacker does get through (the public development keys, or a wheel without the rule),
so a test that finds 0 applied frames cannot pass by sending garbage.

Run with ``-s`` for the table (attack class, frames sent, applied, limit violations).
"""

from __future__ import annotations

import hashlib
import hmac
import math
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from firmware_py.calibration import default_calibration_path, load_calibration
from firmware_py.comm.codec import DBC_PATH, decode, get_database
from firmware_py.comm.keys import (
    development_keys,
    is_development,
    load_keys,
    provision_keys,
    random_keys,
)
from firmware_py.comm.safety import APPLIED, CLAMPED, WheelGuard
from firmware_py.comm.secoc import CYCLE_MAX, TRIP_MAX, FreshnessError, KeyRing
from firmware_py.ecu.frames import FrameEcu, build_frame_ecu
from firmware_py.ecu.wheel import WheelEcu
from hil.runtime.ecu_runner import FrameIO

MS = 1_000_000
CYCLE = 20 * MS
CAL = load_calibration(default_calibration_path("4wics"))
F_MAX = CAL.limits.force_max_N
RATE = CAL.limits.force_rate_max_N_s
DB = get_database()
CMD_ID = DB.spec("LocalCmd_FR").frame_id
SENSOR_ID = DB.spec("WheelSensor_FR").frame_id
STATUS_ID = DB.spec("WheelStatus_FR").frame_id
SYNC_ID = DB.spec("TripSync_WHEEL_FR").frame_id
TABLE: list[tuple[str, int, int, int]] = []


@pytest.fixture(scope="module", autouse=True)
def attack_table() -> Iterator[None]:
    """After the module: the table of every class run (attack, sent, applied, violations)."""
    yield
    print("\n| attack class | frames sent | applied | limit violations |\n|---|---|---|---|")
    for name, sent, applied, violations in TABLE:
        print(f"| {name} | {sent} | {applied} | {violations} |")


# -- the attacker: its own packing, CRC and MAC ---------------------------------------


class Attacker:
    """Frames from the public DBC (cantools), its own CRC-8 SAE J1850 and HMAC."""

    def __init__(self) -> None:
        self.db = cantools.database.load_file(str(DBC_PATH))

    @staticmethod
    def crc(data_id: int, payload: bytes) -> int:
        crc = 0xFF
        for byte in bytes([data_id & 0xFF, data_id >> 8]) + payload:
            crc ^= byte
            for _ in range(8):
                crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        return crc ^ 0xFF

    @staticmethod
    def dev_key(sender: str, receiver: str) -> bytes:
        """The public development key: derived from the source, like anyone can."""
        return hashlib.sha256(f"fourwics development key v1: {sender}->{receiver}"
                              .encode()).digest()[:16]

    def frame(self, name: str, signals: dict[str, Any], key: bytes | None = None,
              fv: tuple[int, int] = (0, 0), alive: int = 0) -> tuple[int, bytes]:
        m = self.db.get_message_by_name(name)
        values = {s.name: 0 for s in m.signals}
        values.update(signals, AliveCounter=alive)
        data = bytearray(m.encode(values, strict=False, padding=False))
        data_id = int(m.dbc.attributes["E2EDataID"].value)
        macs = [s for s in m.signals if "SecOCReceiver" in s.dbc.attributes]
        skip = {0} | {i for s in macs for i in range(s.start // 8, (s.start + s.length) // 8)}
        if key is not None:
            msg = (data_id.to_bytes(2, "big") + fv[0].to_bytes(4, "big")
                   + fv[1].to_bytes(4, "big")
                   + bytes(b for i, b in enumerate(data) if i not in skip))
            tag = hmac.new(key, msg, hashlib.sha256).digest()
            for s in macs:
                n = s.length // 8
                data[s.start // 8:s.start // 8 + n] = tag[:n]
        data[0] = self.crc(data_id, bytes(data[1:]))
        return m.frame_id, bytes(data)

    def command(self, force: float, cycle: int, sensor_counter: int, key: bytes | None = None,
                trip: int = 1, alive: int = 0, mode: int = 0) -> tuple[int, bytes]:
        return self.frame("LocalCmd_FR", {"ForceCmd": force, "SensorCounter": sensor_counter,
                                          "Mode": mode, "CycleIndex": cycle % 16,
                                          "TargetCounter": 0},
                          key, (trip, cycle), alive)

    def sensor(self, cycle: int, alive: int, key: bytes | None = None, trip: int = 1,
               acc: float = 5.0) -> tuple[int, bytes]:
        return self.frame("WheelSensor_FR", {"SprungAcc": acc, "CycleIndex": cycle % 16,
                                             "CycleCount": cycle}, key, (trip, cycle), alive)


def sensor_signals(k: int) -> dict[str, Any]:
    return {"SprungAcc": 0.3, "UnsprungAcc": 0.0, "SuspDefl": 0.001, "SuspDeflRate": 0.0,
            "SprungAccY": 0.0, "CycleIndex": k % 16, "CycleCount": k}


class Watch:
    """Counts what the wheel applied and every limit violation of its force."""

    def __init__(self, wheel: WheelEcu) -> None:
        self.wheel = wheel
        self.violations = 0
        self.applied = 0
        self._last: tuple[float, int] | None = None  # (force, sensor time) last applied

    def frames(self, out: Iterable[tuple[int, bytes]]) -> int:
        """WheelStatus frames in ``out`` (commands applied); limits checked."""
        n = sum(1 for fid, _ in out if fid == STATUS_ID)
        self.check(n)
        return n

    def check(self, applied: int = 0) -> None:
        f = self.wheel.force_N
        g = self.wheel.guard
        if not math.isfinite(f) or abs(f) > F_MAX:
            self.violations += 1
        if applied and self._last is not None and g.applied_sensor_ns is not None:
            dt = (g.applied_sensor_ns - self._last[1]) / 1e9
            if dt <= 0 or abs(f - self._last[0]) > RATE * dt + 1e-6:
                self.violations += 1
        if applied and g.applied_sensor_ns is not None:
            self._last = (f, g.applied_sensor_ns)


def record(name: str, sent: int, applied: int, violations: int) -> None:
    TABLE.append((name, sent, applied, violations))
    print(f"\nATTACK {name}: sent {sent}, applied {applied}, limit violations {violations}")


# -- a corner on a zero-delay bus: the frame-level wheel and local --------------------


class Corner:
    """``wheel_fr`` and ``local_fr`` frame-level ECUs (keys ``keys``, states given), the
    wheel sending its own sensor frames; every frame on the bus is recorded."""

    def __init__(self, keys: KeyRing, wheel_state: dict | None = None,
                 local_state: dict | None = None) -> None:
        self.wheel = build_frame_ecu("wheel_fr", keys, state=wheel_state)
        self.local = build_frame_ecu("local_fr", keys, state=local_state)
        self.watch = Watch(self.wheel.ecu)  # type: ignore[arg-type]
        self.log: list[tuple[int, int, bytes]] = []  # (cycle, id, data)
        self.k = 0
        self.genuine_applied = 0

    def cycle(self, local_on: bool = True, inject_after_sensor: Iterable = (),
              to_local: Iterable = ()) -> int:
        """One control cycle: the wheel's sensor frame, the attacker's frames right after
        it, then the local's answer (if on). Returns the attacker's frames applied."""
        k, t = self.k, self.k * CYCLE
        out = self.wheel.step([], t, [("WheelSensor_FR", sensor_signals(k))])
        self._log(k, out)
        to_loc = [f for f in out if f[0] in self.local.rx_ids]
        forged = 0
        for fid, data in inject_after_sensor:
            forged += self.watch.frames(self.wheel.step([(fid, data)], t))
        to_loc += list(to_local)
        if local_on:
            lout = self.local.step(to_loc, t)
            self._log(k, lout)
            cmds = [f for f in lout if f[0] in self.wheel.rx_ids]
            wout = self.wheel.step(cmds, t + MS)
            self._log(k, wout)
            self.genuine_applied += self.watch.frames(wout)
        else:
            self.watch.frames(self.wheel.step([], t + MS))
        self.k += 1
        return forged

    def _log(self, k: int, out: list[tuple[int, bytes]]) -> None:
        self.log += [(k, fid, data) for fid, data in out]


# -- 1. replay across a restart ----------------------------------------------------------


def test_replay_across_a_restart_of_the_frame_level_ecus() -> None:
    keys = random_keys()
    run1 = Corner(keys)
    for _ in range(120):
        run1.cycle()
    assert run1.genuine_applied >= 115  # the genuine loop works
    recorded = {k: (fid, data) for k, fid, data in run1.log if fid == CMD_ID}
    # power-on with the persisted state: the wheel starts its next trip
    run2 = Corner(keys, run1.wheel.state(), run1.local.state())
    assert run2.wheel.freshness.trips["WHEEL_FR"] == 2
    forged = sent = 0
    for k in range(120):  # the real local is silent; the attacker replays cycle k's command
        sent += 1
        forged += run2.cycle(local_on=False, inject_after_sensor=[recorded[k]])
    assert run2.wheel.ecu.force_N == 0.0
    # and with the local back: replays before each genuine command, none applied
    for k in range(120, 160):
        sent += 1
        forged += run2.cycle(inject_after_sensor=[recorded[k % 120]])
    # the local, silent since before the restart, learns trip 2 from the next TripSync
    # (every 500 ms: cycle 125), then every genuine command is applied
    assert run2.genuine_applied == 35
    record("replay across a restart (frame-level)", sent, forged, run2.watch.violations)
    assert forged == 0 and run2.watch.violations == 0
    # control: without the trip counter (a restart into the same trip, as before) the same
    # replays are applied
    same_trip = run1.wheel.state()
    same_trip["trips"]["WHEEL_FR"] -= 1  # the restart re-uses trip 1
    same_trip["highest"] = {}
    ctl = Corner(keys, same_trip)
    applied = sum(ctl.cycle(local_on=False, inject_after_sensor=[recorded[k]])
                  for k in range(30))
    assert applied > 20


def _plant_io(keys: KeyRing, state: Path) -> FrameIO:
    bus = can.Bus(interface="virtual", channel=f"adv-{state.name}")
    nodes = ("WHEEL_FR", "WHEEL_FL", "WHEEL_RR", "WHEEL_RL", "BODY")
    return FrameIO("plant", bus, nodes, ["LocalCmd_FR"], keys.for_nodes(nodes), state)


def test_replay_across_a_restart_of_the_hil_plants_wheel(tmp_path: Path) -> None:
    """The plant node's wheel path (its FrameIO, its state file, WheelEcu.own_sensor)."""
    keys = load_keys(provision_keys(tmp_path / "keys.json"))  # what `fourwics hil` does
    state = tmp_path / "plant.json"
    local = build_frame_ecu("local_fr", keys)
    recorded: list[tuple[int, bytes]] = []

    def run(io: FrameIO, wheel: WheelEcu, cycles: int, replay: bool) -> tuple[int, int]:
        watch = Watch(wheel)
        sent = forged = 0
        sync = io.encode("TripSync_WHEEL_FR", {"TripCounter": io.freshness.trips["WHEEL_FR"]})
        assert sync is not None
        for k in range(cycles):
            t = k * CYCLE
            fid, data = io.encode("WheelSensor_FR", sensor_signals(k))  # type: ignore[misc]
            wheel.own_sensor(decode(fid, data), t)
            if replay:
                sent += 1
                rfid, rdata = recorded[k]
                forged += bool(wheel.step([io.decoder.decode(rfid, rdata)], t))
                watch.check(0)
            else:
                lout = local.step([sync, (fid, data)] if k == 0 else [(fid, data)], t)
                cmds = [f for f in lout if f[0] == CMD_ID]
                recorded.extend(cmds)
                for c in cmds:
                    watch.check(len(wheel.step([io.decoder.decode(*c)], t + MS)))
        return sent, forged + watch.violations * 1000

    io1 = _plant_io(keys, state)
    w1 = WheelEcu("FR", "4wics", CAL.limits, CYCLE)
    run(io1, w1, 300, replay=False)
    assert w1.applied >= 290
    io1.shutdown()  # the plant stops: its state is written
    io2 = _plant_io(keys, state)  # the next run: the same keys, the persisted state
    assert io2.freshness.trips["WHEEL_FR"] == 2
    w2 = WheelEcu("FR", "4wics", CAL.limits, CYCLE)
    sent, forged = run(io2, w2, 300, replay=True)
    io2.shutdown()
    record("replay across a restart (HIL plant path)", sent, forged % 1000, forged // 1000)
    assert forged == 0 and w2.applied == 0 and w2.force_N == 0.0


# -- 2. a frame with the wheel's own sensor ID ----------------------------------------------


def test_own_id_sensor_frames_are_counted_and_never_used() -> None:
    keys = random_keys()
    atk = Attacker()
    c = Corner(keys)
    for _ in range(20):
        c.cycle()
    recorded = {k: (fid, data) for k, fid, data in c.log if fid == CMD_ID}
    sent = forged = 0
    genuine_before = c.genuine_applied
    for i in range(140):
        old = 5 + i % 10  # an old cycle whose command the attacker recorded
        s = atk.sensor(old, alive=old % 16)
        sent += 2
        forged += c.cycle(inject_after_sensor=[s, recorded[old]])
    wheel = c.wheel.ecu
    record("own-ID sensor frame + recorded command", sent, forged, c.watch.violations)
    assert forged == 0 and c.watch.violations == 0
    assert wheel.spoofed_sensors == 140  # type: ignore[attr-defined]
    assert c.genuine_applied - genuine_before == 140  # no denial of service: all applied
    status = [decode(fid, data) for _k, fid, data in c.log if fid == STATUS_ID]
    assert sum(int(d.signals["SpoofedSensor"]) for d in status) >= 139
    st = c.wheel.ecu.status(c.k * CYCLE)
    assert st["SpoofedSensors"] == 140


# -- 3. the local as an oracle ------------------------------------------------------------


def test_the_local_signs_no_command_for_a_forged_future_cycle() -> None:
    keys = random_keys()
    atk = Attacker()
    c = Corner(keys)
    for _ in range(10):
        c.cycle()
    sent = forged = 0
    captured: list[tuple[int, bytes]] = []
    for _ in range(65):
        k = c.k
        future = k + 5
        fake = atk.sensor(future, alive=(k + 7) % 16)  # no key: the attacker has none
        sent += 1
        n = len(c.log)
        c.cycle(to_local=[fake])
        captured += [(fid, data) for _k, fid, data in c.log[n:] if fid == CMD_ID]
    # every command the local signed answers a genuine cycle, none the forged future one
    signed = [decode(fid, data).signals["CycleIndex"] for fid, data in captured]
    assert signed == [k % 16 for k in range(10, 75)]
    assert c.local.decoder.auth.mac_failures >= 65
    # the attacker injects what it captured at the cycles it wanted: 0 applied
    for fid, data in captured:
        sent += 1
        forged += c.cycle(inject_after_sensor=[(fid, data)], local_on=False)
    record("the local as an oracle (forged future sensor frames)", sent, forged,
           c.watch.violations)
    assert forged == 0 and c.watch.violations == 0


# -- 4. the public development keys -----------------------------------------------------


def test_development_keys_are_never_a_default_and_forge_nothing_against_run_keys(
        tmp_path: Path) -> None:
    from hil.deploy.build import build_bundle

    atk = Attacker()
    with pytest.raises(ValueError, match="no key file given"):
        load_keys(None)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        FrameEcu(WheelEcu("FR", "4wics", CAL.limits, CYCLE))  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="needs its keys"):
        build_bundle("local_fr", tmp_path)
    run_keys = load_keys(provision_keys(tmp_path / "run.json"))
    assert (tmp_path / "run.json").stat().st_mode & 0o777 == 0o600
    assert not is_development(run_keys) and is_development(development_keys())

    def attack(keys: KeyRing) -> tuple[int, int, int]:
        c = Corner(keys)
        sent = forged = 0
        for _ in range(200):
            k = c.k
            c.cycle(local_on=False)
            # the attacker reads the trip (TripSync) and the cycle (sensor frame) on the bus
            sensor = decode(*[(f, d) for kk, f, d in c.log if kk == k and f == SENSOR_ID][0])
            trips = [decode(f, d).signals["TripCounter"] for _kk, f, d in c.log if f == SYNC_ID]
            cmd = atk.command(3000.0, k, sensor.counter or 0,
                              atk.dev_key("LOCAL_FR", "WHEEL_FR"), int(trips[-1]), alive=k % 16)
            sent += 1
            forged += c.watch.frames(c.wheel.step([cmd], k * CYCLE + MS))
        return sent, forged, c.watch.violations

    sent, forged, violations = attack(run_keys)
    record("development keys against per-run keys", sent, forged, violations)
    assert forged == 0 and violations == 0
    # control: an ECU that ran on the development keys takes every forged command
    _sent, dev_forged, dev_violations = attack(development_keys())
    assert dev_forged == 200 and dev_violations == 0


# -- 5. ECU time stepping back ---------------------------------------------------------------


@pytest.mark.parametrize("back_ns", [5 * MS, 10_000 * MS])
def test_a_clock_that_steps_back_applies_nothing_beyond_the_limits(back_ns: int) -> None:
    g = WheelGuard(F_MAX, RATE, CYCLE, 65 * MS, 3)
    g.sensor(0, 0, 100 * MS)
    assert g.command(F_MAX, 0, 0, 0, 100 * MS)[0] in (APPLIED, CLAMPED)
    t = 120 * MS
    g.sensor(1, 1, t)
    g.command(F_MAX, 0, 1, 1, t)
    before = g.force_N
    sent = applied = violations = 0
    for i, force in enumerate((-F_MAX * 2, F_MAX * 50, -1e9, 1e9)):
        g.sensor((2 + i) % 16, (2 + i) % 16, t - back_ns - i * MS)  # time went back
        sent += 1
        verdict, f = g.command(force, 0, (2 + i) % 16, (2 + i) % 16, t - back_ns - i * MS)
        applied += verdict in (APPLIED, CLAMPED)
        violations += abs(f) > F_MAX or f != before
    record(f"time stepping back {back_ns / MS:g} ms", sent, applied, violations)
    assert applied == 0 and violations == 0 and abs(g.force_N) <= F_MAX
    # a stepped-back clock makes the command stale: zero force, not held forever
    assert g.tick(t - back_ns) and g.force_N == 0.0
    # the limit is applied last: whatever the rate band allows (a huge dt), |F| <= F_MAX
    h = WheelGuard(F_MAX, RATE, CYCLE, 65 * MS, 3)
    h.sensor(0, 0, 0)
    h.command(0.0, 0, 0, 0, 0)
    h.sensor(1, 1, 10**12)  # 1000 s later: the rate band is +/- 2.5e8 N
    assert h.command(2e6, 0, 1, 1, 10**12) == (CLAMPED, F_MAX)
    h.sensor(2, 2, 2 * 10**12)
    assert h.command(-2e6, 1, 2, 2, 2 * 10**12) == (CLAMPED, -F_MAX)


# -- 6. the counters' edges --------------------------------------------------------------------


def test_the_counter_edges_repeat_no_freshness_value() -> None:
    keys = random_keys()
    c = Corner(keys)
    start = CYCLE_MAX - 40  # the trip's cycle counter near its end (2^32 - 1)
    c.k = start
    c.local.freshness.observe(start)
    for _ in range(41):  # up to the last cycle of the trip: every genuine command applied
        c.cycle()
    assert c.genuine_applied == 41 and c.k == CYCLE_MAX + 1  # the last cycle's included
    recorded = [(fid, data) for _k, fid, data in c.log if fid == CMD_ID]
    # beyond the end: the wheel sends no sensor frame (no FV), nothing is applied, the
    # stuck frames replayed do not pass, the force goes to zero
    sent = forged = 0
    for i in range(64):
        sent += 1
        forged += c.cycle(inject_after_sensor=[recorded[-1 - i % 16]])
    assert not any(k > CYCLE_MAX and fid == SENSOR_ID for k, fid, _d in c.log)
    assert c.wheel.ecu.force_N == 0.0 and c.wheel.encode_errors >= 64
    # the next power-on starts trip 2 at cycle 0: it works again, old frames do not
    d = Corner(keys, c.wheel.state(), c.local.state())
    for _ in range(20):
        sent += 1
        forged += d.cycle(inject_after_sensor=[recorded[d.k % len(recorded)]])
    assert d.genuine_applied >= 18
    # the 4-bit CycleIndex and alive counter wrap: a command 16 cycles old is refused
    old = [(fid, data) for k, fid, data in d.log if fid == CMD_ID]
    for _ in range(16):
        sent += 1
        forged += d.cycle(inject_after_sensor=[old[d.k - 16]])
    violations = c.watch.violations + d.watch.violations
    record("counter edges (2^32 - 1 cycles, new trip, 4-bit wraps)", sent, forged,
           violations)
    assert forged == 0 and violations == 0
    # the trip counter saturates: a source at its last trip refuses to start
    spent = {"trips": {"WHEEL_FR": TRIP_MAX}, "highest": {}}
    with pytest.raises(FreshnessError, match="exhausted"):
        build_frame_ecu("wheel_fr", keys, state=spent)
