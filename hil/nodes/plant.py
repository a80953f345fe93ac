"""Plant node: the vehicle at 1 kHz, the four wheel ECUs and the body sensor ECU.

Sampling and force timing are those of :func:`hil.offline.run_offline`: the road is
sampled on the half-step grid (odd samples held over a step, even samples at the
control instants are the preview), and at each control instant ``t_k = k T`` the
sensors are the state after the last step (``measurements_at(last, -1, preview[k])``).
Frames of cycle k: ``BodyPreview``, ``WheelSensor_FR..RL``, ``BodyImu1``, ``BodyImu2``.

Commands (``LocalCmd_x`` or ``CentralCmd_x``, per the configured controller) go through
:class:`~firmware_py.comm.safety.WheelSafetyGate` (stale/invalid or PASSIVE -> zero
force) and are answered at once with ``WheelStatus_x`` (CmdCounter = the command's
AliveCounter).

* lockstep: after sending cycle k the plant waits for the four commands answering it
  (SensorCounter = this cycle's WheelSensor counter) or ``lockstep_timeout_ms`` of wall
  time (counted), then integrates the whole period with them - exactly the offline
  runner with zero transport delay.
* realtime: the control instants are absolute deadlines (:class:`~hil.runtime.rate.Rate`,
  never skipping: a late plant catches up). Between them the plant sleeps in the bus
  receive and integrates lazily: a command received during 1 ms tick ``j`` (wall time
  since the road start) is applied from tick ``j + 1``, so the plant first integrates up
  to that tick with the old forces in one block. The physics are those of 1 ms ticks,
  at a fraction of the wake-ups. A command that goes stale drops its wheel to zero force
  at the exact tick its timeout expires.

The road starts once every expected controller node's ``Status`` (READY or RUNNING)
was seen (``startup_timeout_s``). At the end ``OUT/plant_result.json`` holds the
plant-rate ride metrics, events, the 50 Hz body series sent and command counts.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.comm.codec import Decoded, NodeState, WheelFault
from firmware_py.comm.freshness import MessageHealth
from firmware_py.comm.safety import WheelSafetyGate
from firmware_py.signals import WHEELS, VehicleMeasurements
from hil.nodes.common import duration_s, load_setup
from hil.offline import (
    SimConfig,
    SimResult,
    collect_series,
    measurements_at,
    result_metrics,
    sample_road,
)
from hil.runtime.clock import MonotonicClock
from hil.runtime.config import DBC_NODES, RunConfig
from hil.runtime.node import LOCKSTEP_STATUS_CYCLES, POLL_S, NodeBase, percentile_us
from hil.runtime.rate import Rate
from plant_sim.vehicle import StepOutputs, VehicleModel

log = logging.getLogger("fourwics.plant")

PLANT_DT_S = 0.001
PLANT_DT_NS = 1_000_000
COMMAND_PREFIX = {"4wics": "LocalCmd_", "centralized": "CentralCmd_"}
BODY_FIELDS = ("heave", "lateral", "driver", "pitch", "roll", "yaw")
RESULT_FILE = "plant_result.json"
PROGRESS_FILE = "plant.progress"
_READY_STATES = (int(NodeState.READY), int(NodeState.RUNNING))


class StartupTimeoutError(RuntimeError):
    """Not every expected controller node reported READY/RUNNING in time."""


def node_status_message(node: str) -> str:
    """``Status_<DBC node>`` of a controller process (center -> Status_CENTER)."""
    return f"Status_{DBC_NODES[node][0]}"


class PlantNode(NodeBase):
    name = "plant"
    priority_offset = 2  # the simulated hardware preempts the controllers it serves

    def __init__(self, cfg: RunConfig, out_dir: Path | None = None) -> None:
        super().__init__(cfg, out_dir)
        setup = load_setup(cfg)
        self.setup = setup
        self.period_ns = setup.period_ns
        self.spc = self.period_ns // PLANT_DT_NS  # plant steps per control cycle
        if self.spc * PLANT_DT_NS != self.period_ns:
            raise ValueError("the control period must be a whole number of 1 ms plant steps")
        self.n_cycles = int(round(duration_s(cfg) * 1e9 / self.period_ns))
        n = self.n_cycles * self.spc
        self.n_steps = n
        road = setup.road
        ri = sample_road(road, PLANT_DT_S, self.n_cycles, self.spc)
        self.z, self.zd, self.yd, self.preview = ri.z_m, ri.zdot_m_s, ri.ydot_m_s, ri.preview
        self.vehicle = VehicleModel(setup.params, speed_m_s=road.speed_m_s, dt_s=PLANT_DT_S)
        prefix = COMMAND_PREFIX.get(cfg.controller)
        self.cmd_msgs = tuple(f"{prefix}{w}" for w in WHEELS) if prefix else ()
        self.expected = cfg.controller_nodes
        self.gates = [WheelSafetyGate() for _ in WHEELS]
        self.forces = [0.0] * 4  # applied from the next step on
        self.faults = [WheelFault(0)] * 4
        self.tick = 0  # plant step index; sim time = tick * 1 ms
        self.cycle = -1
        self.sensor_counter = [-1] * 4  # WheelSensor_x counter sent this cycle
        self.answered = [True] * 4
        self.applied = [0] * 4
        self.late = [0] * 4
        self.missing = [0] * 4
        self.bad_commands = [0] * 4
        self.lockstep_timeouts = 0
        self.timeouts: list[dict[str, Any]] = []  # wheels dropped to zero force (stale)
        self.lockstep_wait_ns: list[int] = []
        self.body: dict[str, list[float]] = {k: [] for k in ("t_s", *BODY_FIELDS)}
        self.rate: Rate | None = None
        self.started = False
        self._cmd_index = {m: i for i, m in enumerate(self.cmd_msgs)}
        self._last: StepOutputs | None = None
        self.outs: list[StepOutputs] = []
        # realtime: wall time of tick 0, ticks integrated so far, latest tick a frame may act at
        self._t0_ns: int | None = None
        self._integrated = 0
        self._cycle_end = 0

    # -- node hooks --------------------------------------------------------------------
    def rx_messages(self) -> list[str]:
        return [*self.cmd_msgs, *(node_status_message(n) for n in self.expected)]

    def now_ns(self) -> int:
        if self._t0_ns is not None:
            return self._wall_tick() * PLANT_DT_NS
        return self.tick * PLANT_DT_NS

    def _wall_tick(self) -> int:
        """Realtime: the tick a frame received now acts from (the next 1 ms boundary)."""
        assert self._t0_ns is not None
        j = -(-(time.monotonic_ns() - self._t0_ns) // PLANT_DT_NS)
        return min(max(j, self._integrated), self._cycle_end)

    def status_faults(self, dbc_node: str) -> int:
        if dbc_node.startswith("WHEEL_"):
            return int(self.faults[WHEELS.index(dbc_node[len("WHEEL_"):])])
        return 0

    # -- frames ------------------------------------------------------------------------
    def _handle(self, d: Decoded) -> None:
        i = self._cmd_index.get(d.name)
        if i is None:
            return
        if not d.ok:
            self.bad_commands[i] += 1
            return
        realtime = self._t0_ns is not None
        arrival = self._wall_tick() if realtime else self.tick
        g = self.gates[i].update(self.io.health[d.name], arrival * PLANT_DT_NS)
        self.faults[i] = g.faults
        self.applied[i] += 1
        # answer first: the actuator has taken the command; the physics catch up after
        self.io.send(f"WheelStatus_{WHEELS[i]}", {
            "CmdCounter": d.counter or 0, "AppliedForce": g.force_N,
            "Faults": int(g.faults | self._event_faults(i))})
        if realtime:
            self._integrate_to(arrival)  # up to the arrival tick with the old forces
        self.forces[i] = g.force_N  # realtime: from the next tick on; lockstep: this period
        if int(d.signals["SensorCounter"]) == self.sensor_counter[i] and not self.answered[i]:
            self.answered[i] = True
        else:
            self.late[i] += 1

    def _event_faults(self, i: int) -> WheelFault:
        f = WheelFault(0)
        last = self._last
        if last is None:
            return f
        if bool(last.bump_stop[-1, i]):
            f |= WheelFault.BUMP_STOP
        if bool(last.lift_off[-1, i]):
            f |= WheelFault.WHEEL_LIFT_OFF
        return f

    def _pump(self, timeout_s: float) -> None:
        r = self.io.recv(timeout_s)
        if r is not None:
            self._handle(r[0])

    def _drain(self, limit: int = 256) -> None:
        """Handle every frame already queued: a late plant must still serve commands."""
        for _ in range(limit):
            r = self.io.recv(0.0)
            if r is None:
                return
            self._handle(r[0])

    # -- start-up ----------------------------------------------------------------------
    def wait_for_nodes(self) -> bool:
        """Send READY status until every expected node's status was seen; False if stopped."""
        want = {node_status_message(n): n for n in self.expected}
        seen: set[str] = set()
        deadline = time.monotonic() + self.cfg.startup_timeout_s
        self.state = NodeState.READY
        self.send_status()
        self.status_wall_due()
        while len(seen) < len(want):
            if self.stop.requested:
                return False
            if time.monotonic() > deadline:
                missing = sorted(n for m, n in want.items() if m not in seen)
                raise StartupTimeoutError(
                    f"plant: no READY/RUNNING status from {', '.join(missing)} within "
                    f"{self.cfg.startup_timeout_s:g} s")
            r = self.io.recv(min(POLL_S, self.status_wall_timeout_s()))
            if r is not None:
                d = r[0]
                if d.ok and d.name in want and int(d.signals["State"]) in _READY_STATES:
                    seen.add(d.name)
            if self.status_wall_due():
                self.send_status()
        return True

    # -- one control instant -------------------------------------------------------------
    def _send_cycle(self, k: int, last: StepOutputs) -> None:
        for i in range(4):
            if not self.answered[i]:
                self.missing[i] += 1
        self.cycle = k
        meas = measurements_at(last, -1, self.preview[k])
        self._record_body(k, meas)
        send = self.io.send
        pv = meas.preview
        send("BodyPreview", {"RoadZ_FR": pv.z_fr_m, "RoadZ_FL": pv.z_fl_m,
                             "RoadY_FR": pv.y_fr_m, "RoadY_FL": pv.y_fl_m})
        for i, w in enumerate(WHEELS):
            s = meas.wheels[i]
            c = send(f"WheelSensor_{w}", {
                "SprungAcc": s.sprung_acc_m_s2, "UnsprungAcc": s.unsprung_acc_m_s2,
                "SuspDefl": s.susp_defl_m, "SuspDeflRate": s.susp_defl_rate_m_s,
                "SprungAccY": s.sprung_acc_y_m_s2})
            self.sensor_counter[i] = -1 if c is None else c
            self.answered[i] = not self.cmd_msgs
        b = meas.body
        send("BodyImu1", {"AccZ": b.acc_z_m_s2, "AccY": b.acc_y_m_s2,
                          "DriverAccZ": b.driver_acc_z_m_s2})
        send("BodyImu2", {"PitchAcc": b.pitch_acc_rad_s2, "RollAcc": b.roll_acc_rad_s2,
                          "YawAcc": b.yaw_acc_rad_s2})
        if k % 10 == 0:  # every 0.2 s of simulated time
            self._progress(k)

    def _record_body(self, k: int, meas: VehicleMeasurements) -> None:
        b = meas.body
        vals = (b.acc_z_m_s2, b.acc_y_m_s2, b.driver_acc_z_m_s2, b.pitch_acc_rad_s2,
                b.roll_acc_rad_s2, b.yaw_acc_rad_s2)
        self.body["t_s"].append(k * self.period_ns / 1e9)
        for name, v in zip(BODY_FIELDS, vals, strict=True):
            self.body[name].append(v)

    def _progress(self, k: int) -> None:
        with contextlib.suppress(OSError):  # progress is a convenience, never a failure
            (self.out_dir / PROGRESS_FILE).write_text(
                f"{k * self.period_ns / 1e9:.3f} {self.n_cycles * self.period_ns / 1e9:.3f}\n")

    def _gate_tick(self, now: int) -> None:
        """Staleness: a command that timed out drops its wheel to zero force."""
        health = self.io.health
        for i, name in enumerate(self.cmd_msgs):
            h: MessageHealth = health[name]
            if h.stale(now) and self.forces[i] != 0.0:
                g = self.gates[i].update(h, now)
                self.forces[i] = g.force_N
                self.faults[i] = g.faults
                last = h.last_good_ns
                self.timeouts.append({"wheel": WHEELS[i], "t_s": now / 1e9,
                                      "last_command_t_s": None if last is None else last / 1e9})

    def _next_stale_tick(self) -> int | None:
        """The first tick at which a wheel still under force sees its command stale."""
        ticks = []
        for i, name in enumerate(self.cmd_msgs):
            h: MessageHealth = self.io.health[name]
            if self.forces[i] != 0.0 and h.last_good_ns is not None:
                ticks.append((h.last_good_ns + h.timeout_ns) // PLANT_DT_NS + 1)
        return min(ticks) if ticks else None

    def _advance(self, s: int, e: int) -> StepOutputs:
        """Integrate steps ``s..e-1`` with the current forces (timed, recorded)."""
        t0 = time.perf_counter_ns()
        last = self.vehicle.advance(np.array(self.forces), self.z[s:e], self.zd[s:e],
                                    self.yd[s:e])
        self.compute_ns.append(time.perf_counter_ns() - t0)
        self._last = last
        self.outs.append(last)
        return last

    def _integrate_to(self, target: int) -> None:
        """Realtime: integrate from the last integrated tick to ``target`` in blocks."""
        while self._integrated < target:
            s = self._integrated
            e = target
            stale = self._next_stale_tick()
            if stale is not None and s < stale < e:
                e = stale
            self._advance(s, e)
            self._integrated = self.tick = e
            self._gate_tick(e * PLANT_DT_NS)

    # -- main loops --------------------------------------------------------------------
    def loop(self) -> int:
        if not self.wait_for_nodes():
            return 0
        self.started = True
        self.state = NodeState.RUNNING
        v = self.vehicle
        last = v.advance(np.zeros(4), np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4)))
        v.reset()
        self._last = last
        done = self._run_lockstep(last) if self.lockstep else self._run_realtime(last)
        self.write_result(done)
        return 0

    def _run_lockstep(self, last: StepOutputs) -> bool:
        timeout_s = self.cfg.lockstep_timeout_ms / 1e3
        for k in range(self.n_cycles):
            if self.stop.requested:
                return False
            s = k * self.spc
            e = s + self.spc
            self.tick = s
            self._send_cycle(k, last)
            t_wait = time.monotonic_ns()
            deadline = t_wait + int(timeout_s * 1e9)
            while not all(self.answered):
                left = deadline - time.monotonic_ns()
                if left <= 0:
                    self.lockstep_timeouts += 1
                    break
                self._pump(min(left / 1e9, POLL_S))
                if self.stop.requested:
                    return False
            self.lockstep_wait_ns.append(time.monotonic_ns() - t_wait)
            self._gate_tick(self.now_ns())
            last = self._advance(s, e)
            if k % LOCKSTEP_STATUS_CYCLES == 0:
                self.send_status()
        self.tick = self.n_steps
        return True

    def _warm_modes(self) -> None:
        """Realtime: discretise the lift-off and bump-stop modes before the road starts.

        A mode met for the first time costs an ``expm`` (5-8 ms here), which would stall
        a 1 ms tick; the vehicle model caches them, so compute them up front.
        """
        mode = getattr(self.vehicle, "_mode", None)  # plant_sim has no public warm-up yet
        if mode is None:
            return
        for lifted in itertools.product((0, 1), repeat=4):
            mode((0, 0, 0, 0, *lifted))
        for side in itertools.product((-1, 0, 1), repeat=4):
            mode((*side, 0, 0, 0, 0))

    def _run_realtime(self, last: StepOutputs) -> bool:
        self._warm_modes()
        clock = MonotonicClock()
        start = clock.now_ns() + 2 * PLANT_DT_NS
        # never skip: every step is integrated; a late plant catches up
        rate = Rate(self.period_ns, clock, start_ns=start, max_lag_periods=None)
        self.rate = rate
        self._t0_ns = start
        for k in range(self.n_cycles + 1):
            tick = k * self.spc
            self._cycle_end = tick  # frames before this instant act within the last period
            while (left := rate.remaining_ns()) > 0:
                self._pump(min(left / 1e9, POLL_S))
                if self.stop.requested:
                    return False
            self._drain()
            rate.mark()
            self._integrate_to(tick)
            if k == self.n_cycles:
                break
            self._send_cycle(k, self._last if self._last is not None else last)
            self.deadline_misses = rate.stats.late_cycles
            if self.status_wall_due():
                self.send_status()
        self.tick = self.n_steps
        return True

    # -- result ------------------------------------------------------------------------
    def result(self, completed: bool) -> dict[str, Any]:
        out: dict[str, Any] = {
            "node": self.name,
            "completed": completed,
            "clock": self.cfg.clock,
            "scenario": self.cfg.scenario,
            "controller": self.cfg.controller,
            "seed": self.cfg.seed,
            "speed_m_s": self.setup.speed_m_s,
            "period_s": self.period_ns / 1e9,
            "plant_dt_s": PLANT_DT_S,
            "cycles": self.cycle + 1,
            "steps": sum(o.heave.shape[0] for o in self.outs),
            "calibration_version": (self.setup.calibration.calibration_version
                                    if self.setup.calibration else None),
            "body_series_50hz": self.body,
            "commands": {"messages": list(self.cmd_msgs), "applied": self.applied,
                         "late": self.late, "missing": self.missing,
                         "bad": self.bad_commands, "timeouts": self.timeouts},
            "lockstep": {"timeouts": self.lockstep_timeouts,
                         "wait_ms": {"p50": _ms(self.lockstep_wait_ns, 50),
                                     "p99": _ms(self.lockstep_wait_ns, 99),
                                     "max": _ms(self.lockstep_wait_ns, 100)}},
            "rate": self.rate.stats.as_dict() if self.rate else None,
        }
        outs = self.outs
        if outs:
            series = collect_series(outs)
            n = series["heave"].shape[0]
            cfg = self.cfg
            sim = SimConfig(scenario=cfg.scenario, controller=cfg.controller,
                            speed_kmh=cfg.speed_kmh, duration_s=n * PLANT_DT_S, seed=cfg.seed,
                            params=self.setup.params)
            t_s = np.asarray((np.arange(n) + 1) * PLANT_DT_S, dtype=np.float64)
            res = SimResult(sim, 1.0 / PLANT_DT_S, t_s, series,
                            self.z[:n], list(self.vehicle.events.bump_stop_steps),
                            list(self.vehicle.events.lift_off_steps))
            out["events"] = {"bump_stop_steps": res.bump_stop_steps,
                             "lift_off_steps": res.lift_off_steps}
            out["metrics"] = result_metrics(res) if n >= 2 * self.spc else None
        return out

    def write_result(self, completed: bool) -> None:
        self.write_json(RESULT_FILE, _jsonable(self.result(completed)))
        self._progress(self.cycle + 1)

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out["integration_compute_us"] = out.pop("compute_us")  # per integrated block
        out["lockstep_timeouts"] = self.lockstep_timeouts
        out["rate"] = self.rate.stats.as_dict() if self.rate else None
        return out


def _ms(values_ns: list[int], q: float) -> float | None:
    v = percentile_us(values_ns, q)
    return None if v is None else v / 1e3


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj

