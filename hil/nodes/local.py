"""Local controller node of one corner: LocalLayer + LocalSafetyGate behind the runner.

Trigger: every ``WheelSensor_x`` frame. A good frame runs the local layer on this
cycle's ``CenterTargetsZ`` - the one whose AliveCounter equals the sensor frame's (both
count control cycles from 0) - waiting for it at most half the lockstep timeout in
lockstep, ``target_wait_ms`` in realtime (then the latest target is used; after three
such misses in a row the realtime wait is dropped, e.g. after a center restart), and
the safety gate (stale/invalid target -> HOLD -> DECAY ->
PASSIVE; limits from the calibration), then sends ``LocalCmd_x`` (ForceCmd,
TargetCounter, SensorCounter, Mode) and ``LocalReport_x``. A bad sensor frame with the
sensor message invalid (3 bad in a row, or stale) sends a PASSIVE zero-force command.
"""

from __future__ import annotations

import time
from pathlib import Path

import can

from firmware_py.comm.codec import Decoded, Mode, NodeState
from firmware_py.comm.safety import LocalGateConfig, LocalSafetyGate
from firmware_py.controllers.local_layer import LocalInputs, LocalLayer
from firmware_py.signals import WHEELS, WheelSensors
from hil.nodes.common import load_setup
from hil.runtime.config import RunConfig
from hil.runtime.node import EventNode

TARGETS_Z = "CenterTargetsZ"
TARGETS_Y = "CenterTargetsY"


class LocalNode(EventNode):
    def __init__(self, cfg: RunConfig, wheel: str, out_dir: Path | None = None) -> None:
        w = wheel.upper()
        if w not in WHEELS:
            raise ValueError(f"unknown wheel {wheel!r}; wheels: {', '.join(WHEELS)}")
        self.wheel = w
        self.index = WHEELS.index(w)
        self.name = f"local_{w.lower()}"
        setup = load_setup(cfg, "4wics")
        cal = setup.calibration
        assert cal is not None and cal.locals is not None
        super().__init__(cfg, setup.period_ns, out_dir)
        self.layer = LocalLayer(cal.locals[self.index], cal.limits)
        self.gate = LocalSafetyGate(LocalGateConfig(
            force_limit_N=cal.limits.force_max_N,
            force_rate_limit_N_per_s=cal.limits.force_rate_max_N_s,
            nominal_cycle_ns=setup.period_ns))
        self.sensor_msg = f"WheelSensor_{w}"
        self.status_msg = f"WheelStatus_{w}"
        self.wait_s = (cfg.lockstep_timeout_ms / 2e3 if self.lockstep
                       else cfg.target_wait_ms / 1e3)
        self.misses_in_row = 0  # realtime: waits that ended without the target
        self._pending: tuple[Decoded, float] | None = None  # lockstep: sensor awaiting target
        self.lockstep_waits = 0
        self.lockstep_timeouts = 0
        self.limited = False
        self.passive_commands = 0

    def status_faults(self, dbc_node: str) -> int:
        now = self.now_ns()
        h = self.io.health
        return (int(not h[TARGETS_Z].valid(now)) | int(not h[self.sensor_msg].valid(now)) << 1
                | int(not h[self.status_msg].valid(now)) << 2 | int(self.limited) << 3)

    def _target_ready(self, sensor: Decoded) -> bool:
        last = self.io.health[TARGETS_Z].last_good
        return last is not None and last.counter == sensor.counter

    def on_frame(self, d: Decoded, msg: can.Message) -> None:
        if d.name == self.sensor_msg:
            if self._pending is not None:  # a new cycle before the old one's target
                self.lockstep_timeouts += 1
                self._run(self._pending[0])
                self._pending = None
            waiting = self.lockstep or (self.wait_s > 0 and self.misses_in_row < 3)
            if waiting and d.ok and not self._target_ready(d):
                self.lockstep_waits += 1
                self._pending = (d, time.monotonic())
                return
            self._run(d)
        elif (d.name == TARGETS_Z and d.ok and self._pending is not None
              and self._target_ready(self._pending[0])):
            sensor = self._pending[0]
            self._pending = None
            self.misses_in_row = 0
            self._run(sensor)

    def poll(self) -> None:
        if self._pending is not None and time.monotonic() - self._pending[1] > self.wait_s:
            self.lockstep_timeouts += 1
            self.misses_in_row += 1
            sensor = self._pending[0]
            self._pending = None
            self._run(sensor)

    def poll_timeout_s(self) -> float:
        if self._pending is None:
            return super().poll_timeout_s()
        left = self.wait_s - (time.monotonic() - self._pending[1])
        return max(0.0, min(left, super().poll_timeout_s()))

    def _run(self, sensor: Decoded) -> None:
        h = self.io.health
        if not sensor.ok:
            if h[self.sensor_msg].valid(self.now_ns()):
                return  # one bad frame: skip the cycle, the wheel holds the last command
            self.begin_cycle()
            self.gate.update(False, False, 0.0, self.now_ns())
            self.passive_commands += 1
            self._send_cmd(0.0, Mode.PASSIVE, 0)
            self.state = NodeState.SAFE
            self.end_cycle()
            return
        self.begin_cycle()
        now = self.now_ns()
        s = sensor.signals
        wheel = WheelSensors(float(s["SprungAcc"]), float(s["UnsprungAcc"]),
                             float(s["SuspDefl"]), float(s["SuspDeflRate"]),
                             float(s["SprungAccY"]))
        tz = h[TARGETS_Z]
        target_valid = tz.valid(now)
        w = self.wheel
        t0 = time.perf_counter_ns()
        # HOLD: an invalid target keeps the last good one (0 before the first)
        out = self.layer.update(LocalInputs(tz.value(f"AccZ_{w}"), h[TARGETS_Y].value(f"AccY_{w}"),
                                            wheel), now)
        g = self.gate.update(target_valid, True, out.force_N, now)
        self.compute_ns.append(time.perf_counter_ns() - t0)
        self.limited = g.limited or out.saturated
        target_counter = tz.last_good.counter if tz.last_good is not None else 0
        self._send_cmd(g.force_N, g.mode, sensor.counter or 0, target_counter)
        rep = out.report
        self.io.send(f"LocalReport_{w}", {
            "TargetCounter": target_counter or 0,
            "ActualAccZ": rep.actual_acc_z_m_s2,
            "ActualAccY": rep.actual_acc_y_m_s2,
            "TrackingError": rep.tracking_error_m_s2,
        })
        self.state = NodeState.SAFE if g.mode is Mode.PASSIVE else NodeState.RUNNING
        self.end_cycle()

    def _send_cmd(self, force_n: float, mode: Mode, sensor_counter: int,
                  target_counter: int | None = 0) -> None:
        self.io.send(f"LocalCmd_{self.wheel}", {
            "ForceCmd": force_n, "TargetCounter": target_counter or 0,
            "SensorCounter": sensor_counter, "Mode": int(mode)})

    def stats(self) -> dict[str, object]:
        out = super().stats()
        out.update(target_waits=self.lockstep_waits, target_wait_timeouts=self.lockstep_timeouts,
                   passive_commands=self.passive_commands, gate_mode=self.gate.mode.name)
        return out
