"""Local ECU of one corner: signal mapping, pairing of a cycle's inputs, local layer, safety gate.

Inputs of control cycle ``k`` (logical execution time, :mod:`firmware_py.comm.let`):
``WheelSensor_x``, ``CenterTargetsZ`` and ``CenterTargetsY`` with cycle ``k``'s
``CycleIndex``, stepped at ``t_k`` (see :mod:`firmware_py.ecu.base`). The local layer
runs on cycle ``k`` as soon as all three are there (in any order), always at ``t_k``; at
its give-up instant (``t_k + give_up_ns``, one hop before the command takes effect at
``t_k + D_apply``) it runs with what it has: a missing target is held (the latest one,
a counted miss), a missing sensor frame means no command for cycle ``k`` (the wheel
keeps its previous one). A good input of a later cycle gives an unfinished cycle up at
once.

Safety: :class:`~firmware_py.comm.safety.LocalSafetyGate` (stale/invalid target, stale
after 2 missed cycles, see :data:`TARGET_MISSED_CYCLES` ->
HOLD -> DECAY -> PASSIVE; the one magnitude and rate limiter, limits from the
calibration). A cycle without a good sensor frame sends nothing while the sensor
message is still valid (the wheel holds its command); once it is invalid (3 bad in a row,
or stale) its give-up sends a PASSIVE zero-force command.
Sends ``LocalReport_x`` then ``LocalCmd_x`` (report first: the center has it before the
plant can start the next cycle).
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.calibration import Calibration
from firmware_py.comm.codec import Decoded, DecodeStatus, Mode, NodeState, get_database
from firmware_py.comm.freshness import FreshnessConfig, MessageHealth
from firmware_py.comm.let import let_table
from firmware_py.comm.safety import LocalGateConfig, LocalSafetyGate
from firmware_py.controllers.local_layer import LocalInputs, LocalLayer
from firmware_py.ecu.base import Ecu, Tx, cycle_index, wheel_sensors
from firmware_py.local_core import finite_signals
from firmware_py.signals import WHEELS
from fourwics_contract import CYCLE_MOD

TARGETS_Z = "CenterTargetsZ"
TARGETS_Y = "CenterTargetsY"
# The targets go stale after 2 missed cycles (+ the jitter margin: 45 ms at 20 ms), not
# the default 3: the local runs on its sensor frames, so a stale target is seen at the
# next sensor cycle after the timeout. With 2 cycles that is the third cycle without a
# target, 40 ms after the first missing one (3 cycles would give 60 ms plus jitter: a
# killed center would miss the 60 ms safe-state target).
TARGET_MISSED_CYCLES = 2
STATUS_PERIOD_NS = get_database().spec("Status_LOCAL_FR").cycle_time_ns


class LocalEcu(Ecu):
    """The local ECU of ``wheel`` (FR, FL, RR, RL) with a ``4wics`` calibration;
    ``give_up_ns``: when (after ``t_k``) it gives a cycle's inputs up (default: the LET
    table of the calibration's period and D_apply)."""

    def __init__(self, wheel: str, cal: Calibration, gate: LocalGateConfig | None = None,
                 give_up_ns: int | None = None) -> None:
        w = wheel.upper()
        if w not in WHEELS:
            raise ValueError(f"unknown wheel {wheel!r}; wheels: {', '.join(WHEELS)}")
        if cal.kind != "4wics" or cal.locals is None:
            raise ValueError(f"a local needs a '4wics' calibration, got {cal.kind!r}")
        super().__init__(f"LOCAL_{w}")
        targets = FreshnessConfig(missed_cycles=TARGET_MISSED_CYCLES)
        for name in (TARGETS_Z, TARGETS_Y):
            self.health[name] = MessageHealth.for_message(name, targets)
        self.wheel = w
        self.index = WHEELS.index(w)
        self.period_ns = cal.control_period_ns
        if give_up_ns is None:
            give_up_ns = let_table(self.period_ns, cal.apply_delay_ns).input_give_up_ns(
                self.dbc_node)
        if not 0 <= give_up_ns < self.period_ns:
            raise ValueError(f"give_up_ns must be in [0, {self.period_ns}), got {give_up_ns}")
        self.give_up_ns = give_up_ns
        self.layer = LocalLayer(cal.locals[self.index])
        self.gate = LocalSafetyGate(gate or LocalGateConfig(
            force_limit_N=cal.limits.force_max_N,
            force_rate_limit_N_per_s=cal.limits.force_rate_max_N_s,
            nominal_cycle_ns=cal.control_period_ns))
        self.sensor_msg = f"WheelSensor_{w}"
        self.status_msg = f"WheelStatus_{w}"
        self.cmd_msg = f"LocalCmd_{w}"
        self.report_msg = f"LocalReport_{w}"
        self.trigger = self.sensor_msg
        self.inputs = (self.sensor_msg, TARGETS_Z, TARGETS_Y)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.layer.reset()
        self.gate.reset()
        self._open_ns = None  # t_k of the cycle whose inputs are gathering
        self._done_ns = -1  # t_k of the last cycle run or given up
        self.limited = False
        self.given_up = 0  # cycles run (or skipped) at their give-up instant
        self.passive_commands = 0
        self.bad_frames = 0  # frames the codec rejected (CRC, DLC, range, counter, MAC)
        self._bad_ns: int | None = None  # when the last one came

    # -- pairing -----------------------------------------------------------------------
    def _have(self, message: str, t_ns: int) -> bool:
        return self.health[message].last_good_ns == t_ns

    def flush(self, now_ns: int) -> list[Tx]:
        """Give the gathering cycle up: run it with the held target; without a good
        sensor frame, send PASSIVE zero force if the sensor message is invalid, else
        nothing (the wheel keeps its command)."""
        t = self._open_ns
        if t is None:
            return []
        self._open_ns = None
        self._done_ns = t
        self.given_up += 1
        k = t // self.period_ns
        self.misses += [(k, m) for m in self.inputs if not self._have(m, t)]
        if self._have(self.sensor_msg, t):
            sensor = self.health[self.sensor_msg].last_good
            assert sensor is not None
            return self._run(sensor, t)
        if self.health[self.sensor_msg].valid(t):
            return []
        self.gate.update(False, False, 0.0, t)
        self.passive_commands += 1
        self.state = NodeState.SAFE
        return [self._cmd(0.0, Mode.PASSIVE, 0, 0, k % CYCLE_MOD)]

    def step(self, rx: Sequence[Decoded], now_ns: int) -> list[Tx]:
        tx: list[Tx] = []
        for d in rx:
            if d.ok and not finite_signals(d.signals):
                # not from the codec (it cannot decode one); the law must never see it
                d = Decoded(d.name, d.frame_id, DecodeStatus.OUT_OF_RANGE)
            if not d.ok and d.name in self.health:
                self.bad_frames += 1
                self._bad_ns = now_ns
            if d.name not in self.inputs:
                self.accept(d, now_ns)
                continue
            # a good input is stepped at its cycle's instant; a bad sensor frame has no
            # cycle: it counts for the one whose instant is the latest by now
            t = now_ns if d.ok else now_ns - now_ns % self.period_ns
            if t <= self._done_ns or (self._open_ns is not None and t < self._open_ns):
                continue  # an input of a cycle run or given up already: too late
            if self._open_ns is not None and t > self._open_ns:
                tx += self.flush(now_ns)  # a later cycle began: give the open one up
            self.accept(d, t)
            if not d.ok and d.name != self.sensor_msg:
                continue  # a bad target: counted in its health only
            self._open_ns = t
            if all(self._have(m, t) for m in self.inputs):
                self._open_ns = None
                self._done_ns = t
                sensor = self.health[self.sensor_msg].last_good
                assert sensor is not None
                tx += self._run(sensor, t)
        deadline = self.deadline_ns()
        if not rx and deadline is not None and now_ns >= deadline:
            tx += self.flush(now_ns)
        return tx

    # -- one control cycle ---------------------------------------------------------------
    def _run(self, sensor: Decoded, t_ns: int) -> list[Tx]:
        h = self.health
        cycle = cycle_index(sensor) or 0
        tz = h[TARGETS_Z]
        target_valid = tz.valid(t_ns)
        w = self.wheel
        # HOLD: an invalid target keeps the last good one (0 before the first)
        out = self.layer.update(LocalInputs(tz.value(f"AccZ_{w}"), h[TARGETS_Y].value(f"AccY_{w}"),
                                            wheel_sensors(sensor.signals)), t_ns)
        g = self.gate.update(target_valid, True, out.force_N, t_ns)
        self.cycles += 1
        self.limited = g.limited
        target_counter = tz.last_good.counter if tz.last_good is not None else 0
        rep = out.report
        self.state = NodeState.SAFE if g.mode is Mode.PASSIVE else NodeState.RUNNING
        return [(self.report_msg, {
            "TargetCounter": target_counter or 0,
            "ActualAccZ": rep.actual_acc_z_m_s2,
            "ActualAccY": rep.actual_acc_y_m_s2,
            "TrackingError": rep.tracking_error_m_s2,
            "CycleIndex": cycle,
        }), self._cmd(g.force_N, g.mode, sensor.counter or 0, target_counter or 0, cycle)]

    def _cmd(self, force_n: float, mode: Mode, sensor_counter: int, target_counter: int,
             cycle: int) -> Tx:
        return (self.cmd_msg, {"ForceCmd": force_n, "TargetCounter": target_counter,
                               "SensorCounter": sensor_counter, "Mode": int(mode),
                               "CycleIndex": cycle})

    def faults(self, now_ns: int) -> int:
        """Bit 0 target stale, 1 sensor stale, 2 wheel status stale, 3 force limited, 4 a
        bad frame received within the last Status period."""
        h = self.health
        bad = self._bad_ns is not None and now_ns - self._bad_ns <= STATUS_PERIOD_NS
        return (int(not h[TARGETS_Z].valid(now_ns)) | int(not h[self.sensor_msg].valid(now_ns)) << 1
                | int(not h[self.status_msg].valid(now_ns)) << 2 | int(self.limited) << 3
                | int(bad) << 4)

    def counters(self) -> dict[str, int]:
        return {"cycles": self.cycles, "given_up": self.given_up,
                "passive_commands": self.passive_commands, "bad_frames": self.bad_frames}
