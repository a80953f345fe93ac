"""Stateful property tests (hypothesis RuleBasedStateMachine) of the two safety gates.

Each machine drives a real ECU (:class:`LocalEcu`, :class:`WheelEcu`) with codec frames
in any order: good and corrupted frames, missing frames, gaps and arbitrary times. After
every step it checks the safety properties against the calibration's limits:

* |F| <= force limit;
* |dF| <= force rate limit x dt (dt: the local's time between its commands; the wheel's
  time between the sensor frames the applied commands answer), except a drop to zero
  force, the safe state, which may come at once;
* stale input gives zero force within 3 cycles (the local: a sensor message gone
  invalid gives a PASSIVE zero command; the wheel: 65 ms after its last accepted
  command, i.e. within 3 cycles of the first missing one);
* the decay is monotone (a DECAY force never grows in magnitude nor changes sign);
* a rejected frame never changes the force (the wheel: a bad, foreign, late or
  repeated command; the local: a bad frame sends nothing, unless it makes its message
  invalid, and then the command is zero).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from firmware_py.calibration import default_calibration_path, load_calibration
from firmware_py.comm.codec import (
    Decoded,
    Decoder,
    DecodeStatus,
    Encoder,
    Mode,
    decode,
    encode,
)
from firmware_py.ecu import LocalEcu, WheelEcu

MS = 1_000_000
CYCLE = 20 * MS
CAL = load_calibration(default_calibration_path("4wics"))
F_MAX = CAL.limits.force_max_N
RATE = CAL.limits.force_rate_max_N_s
EPS_N = 1e-6
STALE_NS = 65 * MS  # 3 missed cycles + 0.25 cycle margin (FreshnessConfig)

accelerations = st.floats(-20.0, 20.0, allow_nan=False)
gaps_ns = st.integers(0, 70 * MS)


def _corrupt(fid: int, data: bytes, how: int) -> tuple[int, bytes]:
    if how == 0:  # a flipped bit: bad CRC
        return fid, bytes([data[0] ^ 0x01]) + data[1:]
    return fid, data[:-1]  # a short frame: bad DLC


class _Frames:
    """Frames as their DBC senders encode them and a receiver decodes them."""

    def __init__(self) -> None:
        self.enc: dict[str, Encoder] = {}
        self.dec = Decoder()

    def frame(self, sender: str, name: str, signals: dict[str, Any],
              corrupt: int | None = None) -> Decoded:
        fid, data = self.enc.setdefault(sender, Encoder(sender)).encode(name, signals,
                                                                         strict=False)
        if corrupt is not None:
            fid, data = _corrupt(fid, data, corrupt)
        return self.dec.decode(fid, data)


class LocalGateMachine(RuleBasedStateMachine):
    """The local ECU of FR: sensor and target frames, good or bad, lost cycles. On
    logical execution time: a frame of cycle k is stepped at its instant ``t_k``, and a
    cycle that is not complete runs at its give-up instant (the runner's job)."""

    def __init__(self) -> None:
        super().__init__()
        self.ecu = LocalEcu("FR", CAL)
        self.f = _Frames()
        self.k = 0  # the cycle the next frames belong to
        self.last: tuple[int, float] | None = None  # (time, force) of the last command
        self.bad_sensors_in_row = 0

    def _check(self, cmds: list[dict[str, Any]], t_ns: int) -> None:
        before = self.last
        for c in cmds:
            force, mode = float(c["ForceCmd"]), int(c["Mode"])
            assert abs(force) <= F_MAX + EPS_N
            if before is not None and force != 0.0:
                dt_s = (t_ns - before[0]) / 1e9
                assert abs(force - before[1]) <= RATE * dt_s + EPS_N, (force, before, dt_s)
            if mode == Mode.DECAY and before is not None:
                assert abs(force) <= abs(before[1]) + EPS_N
                assert force * before[1] >= 0.0
            before = (t_ns, force)
        self.last = before

    def _step(self, d: Decoded | None, give_up: bool) -> list[dict[str, Any]]:
        """Step ``d`` at its cycle's instant; with ``give_up`` also the cycle's give-up
        instant when it is still waiting. The commands sent, each checked at the instant
        of the cycle it is for (the local's time: a given-up cycle runs at its t_k)."""
        cmds: list[dict[str, Any]] = []
        if d is not None:
            t_k = self.k * CYCLE
            open_ns = self.ecu.deadline_ns()  # a cycle a later frame may give up
            for n, sig in self.ecu.step([d], t_k):
                if n == "LocalCmd_FR":
                    own = open_ns is None or sig["CycleIndex"] == self.k % 16
                    self._check([sig], t_k if own else open_ns - self.ecu.give_up_ns)
                    cmds.append(sig)
        deadline = self.ecu.deadline_ns()
        if give_up and deadline is not None:
            got = [s for n, s in self.ecu.step([], deadline) if n == "LocalCmd_FR"]
            self._check(got, deadline - self.ecu.give_up_ns)
            cmds += got
        return cmds

    @rule(cycles=st.integers(0, 3))
    def wait(self, cycles: int) -> None:
        """The cycle ends (given up if open); nothing arrives for ``cycles`` more."""
        self._step(None, give_up=True)
        self.k += 1 + cycles

    @rule(acc=accelerations, skip=st.booleans())
    def target(self, acc: float, skip: bool) -> None:
        self.k += int(skip)  # a lost cycle
        d = self.f.frame("CENTER", "CenterTargetsZ", {
            "AccZ_FR": acc, "AccZ_FL": 0.0, "AccZ_RR": 0.0, "AccZ_RL": 0.0,
            "CycleIndex": self.k % 16})
        cmds = self._step(d, give_up=False)
        assert self.ecu.waiting  # for its cycle's sensor frame
        # a later cycle began: the open one (targets only) was given up, PASSIVE where
        # the sensor message is invalid
        assert all(c["Mode"] == Mode.PASSIVE and c["ForceCmd"] == 0.0 for c in cmds)

    @rule(accs=st.lists(accelerations, min_size=1, max_size=16),
          defl=st.floats(-0.15, 0.15), rate=st.floats(-3.0, 3.0),
          lost=st.integers(0, 1))
    def sensors(self, accs: list[float], defl: float, rate: float, lost: int) -> None:
        """A run of sensor frames, one per cycle (``lost`` cycles between them; without
        targets: HOLD, DECAY, PASSIVE)."""
        for acc in accs:
            d = self.f.frame("WHEEL_FR", "WheelSensor_FR", {
                "SprungAcc": acc, "UnsprungAcc": 0.0, "SuspDefl": defl, "SuspDeflRate": rate,
                "SprungAccY": 0.0, "CycleIndex": self.k % 16, "CycleCount": self.k})
            self.bad_sensors_in_row = 0
            # by its give-up instant at the latest, every good sensor frame runs a cycle
            assert len(self._step(d, give_up=True)) == 1
            self.k += 1 + lost

    @rule(which=st.sampled_from(["sensor", "target"]), how=st.integers(0, 1))
    def bad_frame(self, which: str, how: int) -> None:
        force_before = self.last[1] if self.last else 0.0
        if which == "sensor":
            d = self.f.frame("WHEEL_FR", "WheelSensor_FR", {
                "SprungAcc": 1.0, "UnsprungAcc": 0.0, "SuspDefl": 0.0, "SuspDeflRate": 0.0,
                "SprungAccY": 0.0, "CycleIndex": self.k % 16, "CycleCount": self.k}, how)
            self.bad_sensors_in_row += 1
        else:
            d = self.f.frame("CENTER", "CenterTargetsZ", {
                "AccZ_FR": 5.0, "AccZ_FL": 0.0, "AccZ_RR": 0.0, "AccZ_RL": 0.0,
                "CycleIndex": self.k % 16}, how)
        assert not d.ok
        cmds = self._step(d, give_up=which == "sensor")
        t = self.k * CYCLE
        invalid = not self.ecu.health["WheelSensor_FR"].valid(t)
        if which == "sensor":
            self.k += 1  # its cycle was given up
        if invalid and which == "sensor":  # stale or 3 bad in a row: zero at once
            assert len(cmds) == 1 and cmds[0]["ForceCmd"] == 0.0
            assert cmds[0]["Mode"] == Mode.PASSIVE
        else:  # rejected: nothing sent, the force stays
            assert cmds == [] and (self.last[1] if self.last else 0.0) == force_before

    @invariant()
    def gate_force_within_limit(self) -> None:
        assert abs(self.ecu.gate.force_N) <= F_MAX + EPS_N


class WheelGateMachine(RuleBasedStateMachine):
    """The wheel ECU of FR: its own sensor frames (its transmit path), commands
    (answering its latest frame or not, good, corrupted, repeated, unauthentic), frames
    with its own sensor ID from the bus, gaps and staleness checks; safety (limits, rate,
    staleness) and liveness (a fresh, valid command is applied)."""

    def __init__(self) -> None:
        super().__init__()
        self.ecu = WheelEcu("FR", "4wics", CAL.limits, CYCLE)
        self.f = _Frames()
        self.now = 0
        self.k = -1  # the cycle of the wheel's latest sensor frame
        self.sensor_counter = 0
        self.sensor_ns: dict[int, int] = {}  # cycle -> when its sensor frame went out
        self.applied_cycle: int | None = None  # cycle the applied force answers
        self.accepted_ns: int | None = None
        self.answered = False
        self.last_cmd: tuple[int, bytes] | None = None

    def _check_step(self, d: Decoded | None, expect_accept: bool | None) -> None:
        before = self.ecu.force_N
        tx = self.ecu.step([] if d is None else [d], self.now)
        after = self.ecu.force_N
        assert abs(after) <= F_MAX + EPS_N
        if expect_accept:  # liveness: a fresh, valid command is applied
            assert tx, "a fresh, valid command was not applied"
        if tx:  # a WheelStatus: the command was applied
            assert expect_accept is not False
            assert after == tx[0][1]["AppliedForce"]
            if after != 0.0 and self.applied_cycle is not None:
                dt_s = (self.sensor_ns[self.k] - self.sensor_ns[self.applied_cycle]) / 1e9
                assert abs(after - before) <= RATE * dt_s + EPS_N
            self.applied_cycle = self.k
            self.accepted_ns = self.now
            self.answered = True
        elif after != before:  # only the staleness (or invalidity) check drops it, to zero
            assert after == 0.0
        if expect_accept is False:
            assert not tx and (after == before or after == 0.0)
        if self.accepted_ns is None or self.now - self.accepted_ns > STALE_NS:
            assert after == 0.0  # stale: zero force

    @rule(dt=gaps_ns)
    def wait(self, dt: int) -> None:
        self.now += dt
        self._check_step(None, None)

    @rule(lost=st.integers(0, 2))
    def sensor(self, lost: int) -> None:
        """The wheel's own sensor frame goes out (``lost`` cycles of it went missing)."""
        self.k += 1 + lost
        self.sensor_counter = (self.sensor_counter + 1 + lost) % 16
        self.sensor_ns[self.k] = self.now
        fid, data = encode("WheelSensor_FR", {
            "SprungAcc": 0.0, "UnsprungAcc": 0.0, "SuspDefl": 0.0, "SuspDeflRate": 0.0,
            "SprungAccY": 0.0, "CycleIndex": self.k % 16, "CycleCount": self.k,
            "AliveCounter": self.sensor_counter, "Mac_LOCAL": 0, "Mac_CENTRAL": 0})
        self.answered = False
        before = self.ecu.force_N
        assert self.ecu.own_sensor(decode(fid, data), self.now) == []  # its transmit path
        assert self.ecu.force_N in (before, 0.0)

    @precondition(lambda self: self.k >= 0)
    @rule(force=st.floats(-6000.0, 6000.0), mode=st.sampled_from(list(Mode)),
          answer=st.sampled_from(["latest", "older", "other_counter"]))
    def command(self, force: float, mode: Mode, answer: str) -> None:
        cycle, counter = self.k, self.sensor_counter
        if answer == "older":
            cycle -= 1
        elif answer == "other_counter":
            counter = (counter + 5) % 16
        enc = self.f.enc.setdefault("LOCAL_FR", Encoder("LOCAL_FR"))
        self.last_cmd = enc.encode("LocalCmd_FR", {
            "ForceCmd": force, "TargetCounter": 0, "SensorCounter": counter,
            "Mode": int(mode), "CycleIndex": cycle % 16}, strict=False)
        d = self.f.dec.decode(*self.last_cmd)
        fresh = answer == "latest" and not self.answered
        # a fresh, authentic command answering a sensor frame later than the applied one's
        # must be applied (clamped at most): the guard may not simply reject everything
        later = (self.applied_cycle is None
                 or self.sensor_ns[self.k] > self.sensor_ns[self.applied_cycle])
        before = self.ecu.force_N
        # ... and one whose sensor frame is not later (the same instant) is rejected
        self._check_step(d, (later if d.ok else None) if fresh else False)
        if fresh and d.ok and later:
            after = self.ecu.force_N
            if mode == Mode.PASSIVE:
                assert after == 0.0
            if mode == Mode.DECAY:  # monotone: never grows, never changes sign
                assert abs(after) <= abs(before) + EPS_N and after * before >= 0.0

    @rule()
    def spoofed_sensor(self) -> None:
        """A frame with the wheel's own sensor ID from the bus: counted, never used."""
        n = self.ecu.spoofed_sensors
        fid, data = encode("WheelSensor_FR", {
            "SprungAcc": 0.0, "UnsprungAcc": 0.0, "SuspDefl": 0.0, "SuspDeflRate": 0.0,
            "SprungAccY": 0.0, "CycleIndex": (self.k + 1) % 16, "CycleCount": self.k + 1,
            "AliveCounter": (self.sensor_counter + 1) % 16, "Mac_LOCAL": 0, "Mac_CENTRAL": 0})
        self._check_step(decode(fid, data), False)
        assert self.ecu.spoofed_sensors == n + 1

    @precondition(lambda self: self.k >= 0)
    @rule(how=st.sampled_from(["crc", "dlc", "mac", "repeat"]))
    def rejected_frame(self, how: str) -> None:
        if how == "repeat":  # a copy of the last command (a duplicate): REPEATED counter
            if self.last_cmd is None:
                return
            d = self.f.dec.decode(*self.last_cmd)
            assert d.status is DecodeStatus.REPEATED
            self._check_step(d, False)
            return
        if how == "mac":
            d = Decoded("LocalCmd_FR", 0x80, DecodeStatus.BAD_MAC)
        else:
            d = self.f.frame("LOCAL_FR", "LocalCmd_FR", {
                "ForceCmd": 2000.0, "TargetCounter": 0, "SensorCounter": self.sensor_counter,
                "Mode": 0, "CycleIndex": self.k % 16}, 0 if how == "crc" else 1)
        assert not d.ok
        self._check_step(d, False)


# under mutation testing (mutmut runs the tests from its mutants/ copy of the tree) each
# mutant gets fewer, fixed examples: hundreds of mutants times the full search is hours
MUTATING = "mutants" in Path(__file__).resolve().parts
TestLocalGate = LocalGateMachine.TestCase
TestLocalGate.settings = settings(max_examples=25 if MUTATING else 120, stateful_step_count=60,
                                  deadline=None, derandomize=MUTATING)
TestWheelGate = WheelGateMachine.TestCase
TestWheelGate.settings = settings(max_examples=30 if MUTATING else 150, stateful_step_count=60,
                                  deadline=None, derandomize=MUTATING)
