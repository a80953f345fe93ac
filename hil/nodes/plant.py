"""Plant node: the plant loop (:mod:`plant_sim.loop`), four wheel ECUs and the sensor ECUs.

At each control instant ``t_k = k T`` the simulated sensor ECUs send cycle k's frames
(:func:`hil.rig.sensors.sensor_frames`: ``BodyPreview``, ``WheelSensor_FR..RL``,
``BodyImu1``, ``BodyImu2``, CycleIndex ``k mod 16``). Commands (``LocalCmd_x`` or
``CentralCmd_x``, per the configured controller) go to the wheel ECUs
(:class:`~hil.rig.wheels.WheelBank`: stale/invalid or PASSIVE -> zero force), which
answer at once with ``WheelStatus_x``; their forces act on the plant loop.

* lockstep: the plant cycle (:class:`plant_sim.cycle.PlantCycle`, this node its ECU
  side): after sending cycle k the plant waits for the four commands answering it
  (CycleIndex = this cycle's) or ``lockstep_timeout_ms`` of wall time (counted), then
  integrates the whole period with them - exactly the offline runner, which drives
  the same cycle and ECUs through the same codec with zero transport delay.
* realtime: the control instants are absolute deadlines (:class:`~hil.runtime.rate.Rate`,
  never skipping: a late plant catches up). Between them the plant sleeps in the bus
  receive and integrates lazily: a command received during 1 ms tick ``j`` (wall time
  since the road start) is applied from tick ``j + 1``, so the plant first integrates up
  to that tick with the old forces in one block. A command that goes stale drops its
  wheel to zero force at the exact tick its timeout expires.

The road starts once every expected controller node's ``Status`` (READY or RUNNING)
was seen (``startup_timeout_s``). At the end ``OUT/plant_result.json`` holds the
plant-rate ride metrics, events, the 50 Hz body series sent and command counts.
"""

from __future__ import annotations

import contextlib
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.comm.codec import Decoded, NodeState, decode
from firmware_py.ecu import cycle_index
from firmware_py.ecu.table import node
from firmware_py.signals import VehicleMeasurements
from fourwics_contract import CYCLE_MOD, WHEELS
from hil.analysis.ride import plant_metrics
from hil.analysis.stats import p50_p99_max
from hil.can.schedule import send_offsets_ns
from hil.nodes.common import duration_s, load_setup
from hil.rig.calibration import preview_lookahead_m
from hil.rig.sensors import measurements, sensor_frames
from hil.rig.wheels import WheelBank
from hil.runtime.clock import MonotonicClock
from hil.runtime.config import DBC_NODES, RunConfig
from hil.runtime.ecu_runner import POLL_S, lockstep_status_cycles, status_message
from hil.runtime.node import NodeBase
from hil.runtime.rate import Rate
from plant_sim.cycle import Forces, PlantCycle
from plant_sim.loop import PlantLoop, Sample

log = logging.getLogger("fourwics.plant")

PLANT_DT_S = 0.001
PLANT_DT_NS = 1_000_000
BODY_FIELDS = ("heave", "lateral", "driver", "pitch", "roll", "yaw")
RESULT_FILE = "plant_result.json"
PROGRESS_FILE = "plant.progress"
_READY_STATES = (int(NodeState.READY), int(NodeState.RUNNING))


class StartupTimeoutError(RuntimeError):
    """Not every expected controller node reported READY/RUNNING in time."""


def node_status_message(node: str) -> str:
    """``Status_<DBC node>`` of a controller process (center -> Status_CENTER)."""
    return status_message(DBC_NODES[node][0])


class PlantNode(NodeBase):
    name = "plant"
    priority_offset = node("plant").priority_offset  # the node table's

    def __init__(self, cfg: RunConfig, out_dir: Path | None = None) -> None:
        super().__init__(cfg, out_dir)
        setup = load_setup(cfg)
        self.setup = setup
        self.period_ns = setup.period_ns
        self.spc = self.period_ns // PLANT_DT_NS  # plant steps per control cycle
        if self.spc * PLANT_DT_NS != self.period_ns:
            raise ValueError("the control period must be a whole number of 1 ms plant steps")
        self.n_cycles = int(round(duration_s(cfg) * 1e9 / self.period_ns))
        self.loop_ = PlantLoop(setup.params, setup.road, self.n_cycles, self.spc, PLANT_DT_S,
                               preview_lookahead_m(setup.calibration))
        self.n_steps = self.loop_.n_steps
        cal = setup.calibration
        self.bank = WheelBank(cfg.controller, cal.limits if cal else None, self.period_ns)
        self.wheels = self.bank.wheels
        self.cmd_msgs = self.bank.cmd_msgs
        self._cmd_index = {m: i for i, m in enumerate(self.cmd_msgs)}
        self.expected = cfg.controller_nodes
        self.cycle = -1
        self.answered = [True] * 4
        self.late = [0] * 4
        self.missing = [0] * 4
        self.lockstep_timeouts = 0
        self.timeouts: list[dict[str, Any]] = []  # wheels dropped to zero force (stale)
        self.lockstep_wait_ns: list[int] = []
        self.body: dict[str, list[float]] = {k: [] for k in ("t_s", *BODY_FIELDS)}
        self.rate: Rate | None = None
        self.started = False
        # realtime: wall time of tick 0, latest tick a frame may act at
        self._t0_ns: int | None = None
        self._cycle_end = 0
        # realtime: each sensor frame's send offset after the control instant (ns)
        self.offsets_ns = send_offsets_ns([n for _s, n, _v in sensor_frames(
            measurements(self.loop_.sample(0)), 0)], cfg.schedule)
        self._later: list[tuple[int, str, dict[str, float]]] = []  # (offset, frame) due
        self._advance_from = 0  # lockstep: perf_counter_ns when the period's forces were set
        self._slot0_ns = 0

    # -- node hooks --------------------------------------------------------------------
    def rx_messages(self) -> list[str]:
        return [*self.cmd_msgs, *(node_status_message(n) for n in self.expected)]

    def now_ns(self) -> int:
        if self._t0_ns is not None:
            return self._wall_tick() * PLANT_DT_NS
        return self.loop_.tick * PLANT_DT_NS

    def _wall_tick(self) -> int:
        """Realtime: the tick a frame received now acts from (the next 1 ms boundary)."""
        assert self._t0_ns is not None
        j = -(-(time.monotonic_ns() - self._t0_ns) // PLANT_DT_NS)
        return min(max(j, self.loop_.tick), self._cycle_end)

    def status_faults(self, dbc_node: str) -> int:
        if dbc_node.startswith("WHEEL_"):
            return self.wheels[WHEELS.index(dbc_node[len("WHEEL_"):])].faults(self.now_ns())
        return 0

    # -- frames ------------------------------------------------------------------------
    def _handle(self, d: Decoded) -> None:
        i = self._cmd_index.get(d.name)
        if i is None:
            return
        realtime = self._t0_ns is not None
        arrival = self._wall_tick() if realtime else self.loop_.tick
        wheel = self.wheels[i]
        self.bank.sense(*self.loop_.events(), wheel=i)
        # answer first: the actuator has taken the command; the physics catch up after
        for name, signals in wheel.step([d], arrival * PLANT_DT_NS):
            self.io.send(name, signals)
        if not d.ok:
            return
        if realtime:  # (lockstep: the plant cycle applies the forces at the instant)
            self._integrate_to(arrival)  # up to the arrival tick with the old forces
            self.loop_.set_force(i, wheel.force_N)  # from the next tick on
        if cycle_index(d) == self.cycle % CYCLE_MOD and not self.answered[i]:
            self.answered[i] = True
        else:
            self.late[i] += 1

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
                    f"{self.cfg.startup_timeout_s:g} s (--startup-timeout S gives them "
                    "longer)")
            r = self.io.recv(min(POLL_S, self.status_wall_timeout_s()))
            if r is not None:
                d = r[0]
                if d.ok and d.name in want and int(d.signals["State"]) in _READY_STATES:
                    seen.add(d.name)
            if self.status_wall_due():
                self.send_status()
        return True

    # -- one control instant -------------------------------------------------------------
    def send_sensors(self, k: int, sample: Sample) -> None:
        """Plant cycle step 2: cycle ``k``'s sensor frames (realtime: at their slots)."""
        for i in range(4):
            if not self.answered[i]:
                self.missing[i] += 1
        self.cycle = k
        meas = measurements(sample)
        self._record_body(k, meas)
        # realtime: frames of a later slot wait for it (:meth:`_send_slots`)
        later = self._t0_ns is not None
        self._slot0_ns = time.monotonic_ns()  # the cycle's slot 0: the body ECU's frame
        for _sender, name, signals in sensor_frames(meas, k):
            off = self.offsets_ns[name] if later else 0
            if off:
                self._later.append((off, name, signals))
            else:
                self._send_sensor(name, signals)
        self.answered = [not self.cmd_msgs] * 4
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

    def _send_sensor(self, name: str, signals: dict[str, float]) -> None:
        """Send a sensor frame; a wheel ECU sees its own ``WheelSensor_x`` as it went out
        (the frame its commands must answer)."""
        if self.io.send(name, signals) is None or self.io.last_sent is None:
            return
        i = self.bank.sensor_index.get(name)
        if i is not None:
            now = self.now_ns()
            wheel = self.wheels[i]
            before = wheel.force_N
            wheel.step([decode(*self.io.last_sent)], now)  # re-checks staleness too
            if before != 0.0 and wheel.force_N == 0.0:
                self._dropped(i, now)

    def _gate_tick(self, now: int) -> None:
        """Staleness: a command that timed out drops its wheel to zero force."""
        for i in self.bank.gate(now):
            self._dropped(i, now)

    def _dropped(self, i: int, now: int) -> None:
        """Wheel ``i`` went to zero force (its command stale): the plant's force follows;
        recorded with the time of its last accepted command."""
        self.loop_.set_force(i, 0.0)
        last = self.wheels[i].guard.accepted_ns
        self.timeouts.append({"wheel": WHEELS[i], "t_s": now / 1e9,
                              "last_command_t_s": None if last is None else last / 1e9})

    def _next_stale_tick(self) -> int | None:
        """The first tick at which a wheel still under force sees its command stale."""
        ticks = [(t - 1) // PLANT_DT_NS + 1 for w in self.wheels
                 if (t := w.stale_at_ns()) is not None]
        return min(ticks) if ticks else None

    def _advance(self, e: int) -> None:
        """Integrate up to tick ``e`` with the current forces (timed)."""
        t0 = time.perf_counter_ns()
        if self.loop_.advance_to(e) is not None:
            self.compute_ns.append(time.perf_counter_ns() - t0)

    def _integrate_to(self, target: int) -> None:
        """Realtime: integrate from the last integrated tick to ``target`` in blocks."""
        while self.loop_.tick < target:
            e = target
            stale = self._next_stale_tick()
            if stale is not None and self.loop_.tick < stale < e:
                e = stale
            self._advance(e)
            self._gate_tick(e * PLANT_DT_NS)

    def _send_slots(self) -> bool:
        """Realtime: send cycle ``k``'s later-slot frames at their offsets after slot 0
        (when the body ECU's frame went out: the sensors are sampled at the instant, sent
        after the plant integrated up to it), serving commands meanwhile; False if
        stopped."""
        self._later.sort(key=lambda f: f[0])
        instant = self._slot0_ns
        while self._later:
            off = self._later[0][0]
            while (left := instant + off - time.monotonic_ns()) > 0:
                self._pump(min(left / 1e9, POLL_S))
                if self.stop.requested:
                    return False
            while self._later and self._later[0][0] == off:
                _off, name, signals = self._later.pop(0)
                self._send_sensor(name, signals)
        return True

    # -- main loops --------------------------------------------------------------------
    def loop(self) -> int:
        if not self.wait_for_nodes():
            return 0
        self.started = True
        self.state = NodeState.RUNNING
        done = self._run_lockstep() if self.lockstep else self._run_realtime()
        self.write_result(done)
        return 0

    def actuate(self, k: int) -> Forces | None:
        """Plant cycle step 3 (lockstep): the commands answering cycle ``k``, waited for up
        to the lockstep timeout, gated; None when stopped."""
        t_wait = time.monotonic_ns()
        deadline = t_wait + int(self.cfg.lockstep_timeout_ms * 1e6)
        while not all(self.answered):
            left = deadline - time.monotonic_ns()
            if left <= 0:
                self.lockstep_timeouts += 1
                break
            self._pump(min(left / 1e9, POLL_S))
            if self.stop.requested:
                return None
        self.lockstep_wait_ns.append(time.monotonic_ns() - t_wait)
        self._gate_tick(self.now_ns())
        self._advance_from = time.perf_counter_ns()
        return self.bank.forces()

    def _run_lockstep(self) -> bool:
        cycle = PlantCycle(self.loop_, self)
        every = lockstep_status_cycles(self.period_ns)
        for k in range(self.n_cycles):
            if self.stop.requested or not cycle.run_cycle(k):
                return False
            self.compute_ns.append(time.perf_counter_ns() - self._advance_from)
            if k % every == 0:
                self.send_status()
        return True

    def _run_realtime(self) -> bool:
        self.loop_.warm_up()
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
            self.send_sensors(k, self.loop_.sample(k))
            self._cycle_end = tick + self.spc  # commands now act within this period
            if self._later and not self._send_slots():
                return False
            self.deadline_misses = rate.stats.late_cycles
            if self.status_wall_due():
                self.send_status()
        return True

    # -- result ------------------------------------------------------------------------
    def result(self, completed: bool) -> dict[str, Any]:
        loop = self.loop_
        cfg = self.cfg
        out: dict[str, Any] = {
            "node": self.name,
            "completed": completed,
            "clock": cfg.clock,
            "scenario": cfg.scenario,
            "controller": cfg.controller,
            "seed": cfg.seed,
            "speed_m_s": self.setup.speed_m_s,
            "period_s": self.period_ns / 1e9,
            "plant_dt_s": PLANT_DT_S,
            "cycles": self.cycle + 1,
            "steps": loop.tick,
            "calibration_version": (self.setup.calibration.calibration_version
                                    if self.setup.calibration else None),
            "body_series_50hz": self.body,
            "commands": {"messages": list(self.cmd_msgs),
                         "applied": [w.applied for w in self.wheels],
                         "late": self.late, "missing": self.missing,
                         "bad": [w.bad_commands for w in self.wheels],
                         "timeouts": self.timeouts},
            "lockstep": {"timeouts": self.lockstep_timeouts,
                         "wait_ms": p50_p99_max(self.lockstep_wait_ns, 1e-6)},
            "rate": self.rate.stats.as_dict() if self.rate else None,
        }
        if loop.tick:
            plant = loop.result()
            out["events"] = {"bump_stop_steps": plant.bump_stop_steps,
                             "lift_off_steps": plant.lift_off_steps}
            out["metrics"] = (plant_metrics(plant, bump=cfg.scenario == "bump")
                              if loop.tick >= 2 * self.spc else None)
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
