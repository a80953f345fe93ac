"""Plant node: the plant loop (:mod:`plant_sim.loop`), four wheel ECUs and the sensor ECUs.

The plant cycle (:class:`plant_sim.cycle.PlantCycle`, this node its ECU side), in both
clocks. At each control instant ``t_k = k T`` the simulated sensor ECUs send cycle k's
frames (:func:`hil.rig.sensors.sensor_frames`: ``BodyPreview``, ``WheelSensor_FR..RL``,
``BodyImu1``, ``BodyImu2``, CycleIndex ``k mod 16``). Commands (``LocalCmd_x`` or
``CentralCmd_x``, per the configured controller) go to the wheel ECUs
(:class:`~hil.rig.wheels.WheelBank`: stale/invalid or PASSIVE -> zero force) at their
cycle's instant, which answer at once with ``WheelStatus_x``; the wheels' forces act on
the car from ``t_k + D_apply`` (the calibration's; logical execution time,
:mod:`firmware_py.comm.let`), exactly as in the offline runner.

* lockstep: after sending cycle k the plant waits for the four commands answering it
  (CycleIndex = this cycle's) or ``lockstep_timeout_ms`` of wall time (counted), then
  integrates the whole period - exactly the offline runner, which drives the same cycle
  and ECUs through the same codec.
* realtime: the instants are absolute deadlines on the clock the kernel stamps frames
  with (epoch). The sensor frames of cycle k are encoded beforehand and sent at their
  release (``--schedule time-triggered``: the DBC's start offsets; ``burst``: all at the
  instant); then the plant serves the bus until ``t_k + D_apply``: a command that
  arrived (its receive stamp) before that instant is its cycle's, a later one is a
  counted miss (the wheel keeps its previous command). Only then does it integrate the
  period, off the controllers' part of the cycle.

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

import can
import numpy as np

from firmware_py.calibration import DEFAULT_APPLY_DELAY_S
from firmware_py.comm.codec import Decoded, NodeState, decode, get_database
from firmware_py.comm.let import let_table
from firmware_py.ecu import cycle_index
from firmware_py.ecu.table import node
from firmware_py.signals import VehicleMeasurements
from fourwics_contract import WHEELS
from hil.analysis.ride import plant_metrics
from hil.analysis.stats import p50_p99_max
from hil.can.schedule import send_offsets_ns
from hil.nodes.common import duration_s, load_setup
from hil.rig.calibration import preview_lookahead_m
from hil.rig.sensors import measurements, sensor_frames
from hil.rig.wheels import WheelBank
from hil.runtime.config import DBC_NODES, RunConfig
from hil.runtime.ecu_runner import (
    POLL_S,
    MissRecord,
    latest_cycle,
    lockstep_status_cycles,
    nearest_cycle,
    status_message,
)
from hil.runtime.node import NodeBase
from plant_sim.cycle import Forces, PlantCycle
from plant_sim.loop import PlantLoop, Sample
from plant_sim.sensors import SensorNoiseSource, noise_for

log = logging.getLogger("fourwics.plant")

PLANT_DT_S = 0.001
PLANT_DT_NS = 1_000_000
BODY_FIELDS = ("heave", "lateral", "driver", "pitch", "roll", "yaw")
RESULT_FILE = "plant_result.json"
PROGRESS_FILE = "plant.progress"
_READY_STATES = (int(NodeState.READY), int(NodeState.RUNNING))
START_MARGIN_NS = 50_000_000  # realtime: t_0 this long after the road start is decided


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
        cal = setup.calibration
        self.apply_delay_ns = cal.apply_delay_ns if cal else round(DEFAULT_APPLY_DELAY_S * 1e9)
        self.apply_ticks = self.apply_delay_ns // PLANT_DT_NS
        if self.apply_ticks * PLANT_DT_NS != self.apply_delay_ns:
            raise ValueError("D_apply must be a whole number of 1 ms plant steps")
        self.let = let_table(self.period_ns, self.apply_delay_ns, cfg.schedule)
        self.n_cycles = int(round(duration_s(cfg) * 1e9 / self.period_ns))
        self.loop_ = PlantLoop(setup.params, setup.road, self.n_cycles, self.spc, PLANT_DT_S,
                               preview_lookahead_m(setup.calibration))
        # the sensors' errors of every cycle, as the offline runner draws them
        self.noise = SensorNoiseSource(noise_for(cfg.sensor_noise), cfg.seed, self.n_cycles)
        self.n_steps = self.loop_.n_steps
        self.bank = WheelBank(cfg.controller, cal.limits if cal else None, self.period_ns)
        self.wheels = self.bank.wheels
        self.cmd_msgs = self.bank.cmd_msgs
        self._cmd_index = {m: i for i, m in enumerate(self.cmd_msgs)}
        db = get_database()
        self._sensor_ids = {db.spec(m).frame_id: i for m, i in self.bank.sensor_index.items()}
        self.wheel_misses = [MissRecord() for _ in self.wheels]
        # realtime: each command's arrival (receive stamp) after its cycle's instant (us)
        self.arrival_us: list[list[int]] = [[] for _ in self.wheels]
        self.expected = cfg.controller_nodes
        self.cycle = -1
        self.answered = [True] * 4
        self.late = [0] * 4
        self.missing = [0] * 4
        self.lockstep_timeouts = 0
        self.timeouts: list[dict[str, Any]] = []  # wheels dropped to zero force (stale)
        self.lockstep_wait_ns: list[int] = []
        self.release_late_ns: list[int] = []  # realtime: slot-0 send after its instant
        self.body: dict[str, list[float]] = {k: [] for k in ("t_s", *BODY_FIELDS)}
        self.started = False
        self._t0_ns: int | None = None  # realtime: epoch ns of t_0
        self._actuated_ns = 0  # perf_counter_ns when the last period's forces were set
        self._actuated = -1  # the last cycle whose forces were set
        # realtime: each sensor frame's send offset after the control instant (ns)
        names = [n for _s, n, _v in sensor_frames(measurements(self.loop_.sample(0)), 0)]
        self.offsets_ns = send_offsets_ns(names, cfg.schedule)

    # -- node hooks --------------------------------------------------------------------
    def rx_messages(self) -> list[str]:
        return [*self.cmd_msgs, *(node_status_message(n) for n in self.expected)]

    def now_ns(self) -> int:
        """Plant time: realtime the wall clock since t_0, lockstep the integrated ticks."""
        if self._t0_ns is not None:
            return time.time_ns() - self._t0_ns
        return self.loop_.tick * PLANT_DT_NS

    def status_faults(self, dbc_node: str) -> int:
        if dbc_node.startswith("WHEEL_"):
            return self.wheels[WHEELS.index(dbc_node[len("WHEEL_"):])].faults(self.now_ns())
        return 0

    def status_extra(self, dbc_node: str) -> dict[str, int]:
        if dbc_node.startswith("WHEEL_"):
            return self.wheels[WHEELS.index(dbc_node[len("WHEEL_"):])].status_extra()
        return {}

    def send_status(self) -> None:
        """Status of the hosted ECUs, and the freshness sources' TripSync (at start-up,
        while the nodes come up, then every 500 ms)."""
        super().send_status()
        self.io.send_sync()

    # -- frames ------------------------------------------------------------------------
    def _handle(self, d: Decoded, msg: can.Message) -> None:
        """A command: stepped into its wheel ECU at its cycle's instant, unless it came
        after its give-up instant (realtime: ``t_k + D_apply`` by its receive stamp;
        lockstep: its cycle was actuated) - a counted miss."""
        i = self._cmd_index.get(d.name)
        if i is None:
            return
        wheel = self.wheels[i]
        index = cycle_index(d)
        t_now = max(self.cycle, 0) * self.period_ns
        if index is None:  # a bad frame: the wheel counts it (3 in a row: zero force)
            before = wheel.force_N
            for name, signals in wheel.step([d], t_now):
                self.io.send(name, signals)
            if before != 0.0 and wheel.force_N == 0.0:  # observed: the plant records it
                self._dropped(i, t_now)
            return
        if self._t0_ns is not None:
            stamp = round(msg.timestamp * 1e9) - self._t0_ns
            k = latest_cycle(index, (stamp + self.period_ns // 2) // self.period_ns)
            self.arrival_us[i].append((stamp - k * self.period_ns) // 1000)
            instant = k * self.period_ns + self.apply_delay_ns
            lateness = stamp - instant
            if lateness < 0 and k <= self._actuated:  # in time, but the plant was late
                lateness = max(time.time_ns() - self._t0_ns - instant, 0)
        else:
            k = nearest_cycle(index, self.cycle)
            lateness = 0 if k <= self._actuated else -1
        if lateness >= 0 or k > self.cycle:
            self.late[i] += 1
            self.wheel_misses[i].late(k, d.name, max(lateness, 0))
            return
        for name, signals in wheel.step([d], k * self.period_ns):
            self.io.send(name, signals)
        if k == self.cycle:
            self.answered[i] = True

    def _pump(self, timeout_s: float) -> None:
        r = self.io.recv(timeout_s)
        if r is not None:
            self._handle(*r)

    def _serve_until(self, wall_ns: int) -> bool:
        """Realtime: handle frames until epoch ``wall_ns``; then what is already queued
        (its stamps decide). False if stopped."""
        while (left := wall_ns - time.time_ns()) > 0:
            self._pump(min(left / 1e9, POLL_S))
            if self.stop.requested:
                return False
        for _ in range(256):
            r = self.io.recv(0.0)
            if r is None:
                break
            self._handle(*r)
        return True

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

    # -- the plant cycle's ECU side -------------------------------------------------------
    def send_sensors(self, k: int, sample: Sample) -> None:
        """Plant cycle step 2: cycle ``k``'s sensor frames (realtime: encoded now, sent
        at their release instants)."""
        if k:
            self.compute_ns.append(time.perf_counter_ns() - self._actuated_ns)
        for i in range(4):
            if not self.answered[i]:
                self.missing[i] += 1
        self.cycle = k
        meas = measurements(sample, self.noise.row(k))
        self.bank.sense(sample.bump_stop, sample.lift_off)
        self._record_body(k, meas)
        frames = [(self.offsets_ns[name] if self._t0_ns is not None else 0,
                   self.io.encode(name, signals))
                  for _sender, name, signals in sensor_frames(meas, k)]
        self.answered = [not self.cmd_msgs] * 4
        t_k = k * self.period_ns
        if self._t0_ns is None:
            for _off, frame in frames:
                if frame is not None and self.io.send_frame(*frame):
                    self._wheel_sees(*frame, t_k)
        else:
            instant = self._t0_ns + t_k
            for off in sorted({off for off, _f in frames}):
                if not self._serve_until(instant + off):
                    return
                if off == 0:
                    self.release_late_ns.append(time.time_ns() - instant)
                for o, frame in frames:
                    if o == off and frame is not None and self.io.send_frame(*frame):
                        self._wheel_sees(*frame, t_k)

    def actuate(self, k: int) -> Forces | None:
        """Plant cycle step 3: the commands answering cycle ``k`` (realtime: those that
        arrived by ``t_k + D_apply``; lockstep: waited for up to the lockstep timeout),
        gated at ``t_k``; None when stopped."""
        if self._t0_ns is not None:
            if not self._serve_until(self._t0_ns + k * self.period_ns + self.apply_delay_ns):
                return None
        elif not self._wait_lockstep():
            return None
        for i, m in enumerate(self.cmd_msgs):
            if not self.answered[i]:
                self.wheel_misses[i].missing(k, m)
        self._gate(k * self.period_ns)
        self._actuated = k
        self._actuated_ns = time.perf_counter_ns()
        return self.bank.forces()

    def _wait_lockstep(self) -> bool:
        t_wait = time.monotonic_ns()
        deadline = t_wait + int(self.cfg.lockstep_timeout_ms * 1e6)
        while not all(self.answered):
            left = deadline - time.monotonic_ns()
            if left <= 0:
                self.lockstep_timeouts += 1
                break
            self._pump(min(left / 1e9, POLL_S))
            if self.stop.requested:
                return False
        self.lockstep_wait_ns.append(time.monotonic_ns() - t_wait)
        return True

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

    def _gate(self, now: int) -> None:
        """Staleness at the cycle's instant: a command that timed out drops its wheel to
        zero force."""
        for i in self.bank.gate(now):
            self._dropped(i, now)

    def _wheel_sees(self, frame_id: int, data: bytes, t_ns: int) -> None:
        """A wheel ECU sees its own ``WheelSensor_x`` as it went out (the frame its
        commands must answer), stepped at its cycle's instant ``t_ns`` as offline."""
        i = self._sensor_ids.get(frame_id)
        if i is None:
            return
        wheel = self.wheels[i]
        before = wheel.force_N
        for name, signals in wheel.own_sensor(decode(frame_id, data), t_ns):
            self.io.send(name, signals)
        if before != 0.0 and wheel.force_N == 0.0:  # it re-checks staleness too
            self._dropped(i, t_ns)

    def _dropped(self, i: int, now: int) -> None:
        """Wheel ``i`` went to zero force (its command stale), recorded with the time of
        its last accepted command (the plant applies it with the cycle's forces)."""
        last = self.wheels[i].guard.accepted_ns
        self.timeouts.append({"wheel": WHEELS[i], "t_s": now / 1e9,
                              "last_command_t_s": None if last is None else last / 1e9})

    # -- main loops --------------------------------------------------------------------
    def loop(self) -> int:
        if not self.lockstep:
            # before the first status: a warm-up between status frames (seconds under
            # load) was a gap in Status_BODY/WHEEL_x, counted as deadline misses
            self.loop_.warm_up()
        if not self.wait_for_nodes():
            return 0
        self.io.send_sync()  # the trips once more, right before the road's first frames
        self.started = True
        self.state = NodeState.RUNNING
        done = self._run()
        self.write_result(done)
        return 0

    def _run(self) -> bool:
        cycle = PlantCycle(self.loop_, self, self.apply_ticks)
        every = lockstep_status_cycles(self.period_ns)
        if not self.lockstep:
            self._t0_ns = time.time_ns() + START_MARGIN_NS
        for k in range(self.n_cycles):
            if self.stop.requested or not cycle.run_cycle(k):
                return False
            if k % 10 == 0:  # every 0.2 s of simulated time, after the period's work
                self._progress(k)
            if self.lockstep:
                if k % every == 0:
                    self.send_status()
            else:
                self.deadline_misses = sum(1 for x in self.release_late_ns
                                           if x > self.period_ns // 2)
                if self.status_wall_due():
                    self.send_status()
        self.compute_ns.append(time.perf_counter_ns() - self._actuated_ns)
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
            "release": self.release_stats(),
            "let": self.let_stats(),
            "t0_epoch_ns": self._t0_ns,  # realtime: cycle 0's instant on the stamps' clock
            # per command message (the wheels' inputs), in wheel order
            "command_arrival_us": {w.cmd_msg: a for w, a in zip(self.wheels, self.arrival_us,
                                                                 strict=True)
                                   if w.cmd_msg is not None and a},
            # the trips this run's sensor ECUs authenticated with (the offline twin's)
            "secoc": {"trips": dict(sorted(self.io.freshness.trips.items())),
                      "spoofed_sensors": [w.spoofed_sensors for w in self.wheels]},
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

    def release_stats(self) -> dict[str, Any] | None:
        """Realtime: how late the cycles' first frames went out after their instants
        (us), and how many were over half a period late (the plant's deadline misses)."""
        if not self.release_late_ns:
            return None
        return {"lateness_us": p50_p99_max(self.release_late_ns, 1e-3),
                "late_cycles": sum(1 for x in self.release_late_ns if x > self.period_ns // 2)}

    def let_stats(self) -> dict[str, Any]:
        """The wheel ECUs' LET record: per wheel the commands that missed ``t_k +
        D_apply`` (cycle, lateness)."""
        return {"apply_delay_ms": self.apply_delay_ns / 1e6, "schedule": self.let.schedule,
                "wheels": {w.dbc_node: {"node": w.dbc_node, **r.as_dict()}
                           for w, r in zip(self.wheels, self.wheel_misses, strict=True)
                           if w.cmd_msg is not None}}

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out["integration_compute_us"] = out.pop("compute_us")  # per period after actuation
        out["lockstep_timeouts"] = self.lockstep_timeouts
        out["release"] = self.release_stats()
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
