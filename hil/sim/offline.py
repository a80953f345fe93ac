"""In-process co-simulation: the plant at 1 kHz and the very ECU applications of the HIL.

The plant cycle (:class:`plant_sim.cycle.PlantCycle`) with every ECU in this process:
at each control instant ``t_k = k T`` the simulated sensor ECUs (:mod:`hil.rig.sensors`)
send what they sample (the state at ``t_k``, accelerations under the force held during
the previous period, and the road under the front wheels: the preview sensor). Every
frame goes through the codec (encode, then decode: the same quantisation, counters and
CRCs as on the bus) to the ECUs of :mod:`firmware_py.ecu` (center, locals, centralized,
wheels), in send order with zero transport delay, each stepped at its cycle's instant
(logical execution time: exactly what the lockstep HIL and, without misses, the
real-time HIL compute). The wheel ECUs' gated forces act on the plant from ``t_k +
D_apply`` (the calibration's ``apply_delay_s``) until the next command. A run's LET
misses can be replayed (``SimConfig.misses``: those frames do not reach their receiver,
which gives the cycle up at its give-up instant as on the bus). Deterministic for a
seed: nothing here reads a clock unless ``clock_ns`` is given.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from firmware_py.calibration import DEFAULT_APPLY_DELAY_S, Calibration
from firmware_py.comm.auth import sync_message, trip_sources
from firmware_py.comm.codec import Decoded, Decoder, Encoder, decode, get_database
from firmware_py.comm.keys import development_keys, load_keys, random_keys
from firmware_py.comm.secoc import Freshness, KeyRing
from firmware_py.ecu import Ecu
from firmware_py.ecu.table import CONTROLLERS as TABLE_CONTROLLERS
from firmware_py.ecu.table import NODES, build_ecu, calibration_kind
from firmware_py.signals import VehicleMeasurements
from hil.analysis.let import COMPARED_MESSAGES, OfflineTwin
from hil.analysis.ride import BODY_SIGNAL_SOURCES, plant_metrics
from hil.rig.calibration import (
    control_period_ns,
    controller_calibration,
    delay_warning,
    preview_lookahead_m,
)
from hil.rig.sensors import measurements, sensor_frames
from hil.rig.wheels import WheelBank
from hil.runtime.config import RunConfig
from plant_sim.cycle import Forces, PlantCycle
from plant_sim.loop import PlantLoop, PlantResult, Sample, default_duration_s
from plant_sim.params import PAPER, VehicleParams, fingerprint, load_params, with_payload
from plant_sim.roads import Road, check_scenario, make_road
from plant_sim.sensors import SensorNoiseSource, noise_for

FloatArray = NDArray[np.float64]
# the controller configurations of the node table, in report order ("locals-only" is
# 4WICS with the center's targets at zero: the ablation)
CONTROLLERS = ("passive", "centralized", "centralized-preview", "4wics", "locals-only")
assert set(CONTROLLERS) == set(TABLE_CONTROLLERS)
FrameHook = Callable[[int, str, int, bytes], None]  # (time ns, sender DBC node, id, data)


@dataclass(frozen=True)
class SimConfig:
    """One offline run. ``speed_kmh``/``duration_s`` default per scenario.

    ``params`` is the nominal vehicle: the controllers' calibrations must match it.
    ``apply_delay_s``: D_apply, when each command of cycle k takes effect (``t_k +
    D_apply``; default the calibration's, as in the HIL). ``misses``: frames to treat as
    missed at their receiver (a HIL run's LET misses, to re-simulate it exactly).
    ``payload_kg`` (kg, >= 0) is added to the plant's sprung body at the seat position
    (:func:`plant_sim.params.with_payload`), so the plant is :attr:`plant_params` while
    the controllers keep the nominal calibration (the paper's sprung-mass variation).
    """

    scenario: str = "c-road"
    controller: str = "4wics"
    speed_kmh: float | None = None
    duration_s: float | None = None
    seed: int = 0
    plant_dt_s: float = 0.001
    apply_delay_s: float | None = None  # D_apply (s); None: the calibration's
    params: VehicleParams = PAPER
    calibration_path: Path | None = None
    payload_kg: float = 0.0
    # (receiver DBC node, cycle, message): frames that miss their instant there
    misses: tuple[tuple[str, int, str], ...] = ()
    keys_path: Path | None = None  # SecOC key file (None: a random set in memory)
    development_keys: bool = False  # the public development set (asked for by name)
    # the freshness sources' trip counters (a HIL run's twin: the run's; default 1 each)
    trips: tuple[tuple[str, int], ...] = ()
    # the sensors' measurement noise (plant_sim.sensors.SENSOR_NOISE, seeded by ``seed``);
    # False: the paper's ideal sensors
    sensor_noise: bool = True

    def __post_init__(self) -> None:
        check_scenario(self.scenario)
        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}; choose from "
                             f"{', '.join(CONTROLLERS)}")
        if self.speed_kmh is not None and not (
                self.speed_kmh > 0 and math.isfinite(self.speed_kmh)):
            raise ValueError(f"speed must be > 0 km/h, got {self.speed_kmh}")
        if self.duration_s is not None and not (self.duration_s > 0
                                                and math.isfinite(self.duration_s)):
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if self.apply_delay_s is not None and not (math.isfinite(self.apply_delay_s)
                                                   and self.apply_delay_s >= 0):
            raise ValueError(f"apply delay must be >= 0 s, got {self.apply_delay_s}")
        if not (math.isfinite(self.payload_kg) and self.payload_kg >= 0.0):
            raise ValueError(f"payload must be a finite mass >= 0 kg, got {self.payload_kg}")

    @property
    def plant_params(self) -> VehicleParams:
        """The simulated vehicle: :attr:`params` with the payload on the sprung body."""
        return with_payload(self.params, self.payload_kg)

    @property
    def resolved_duration_s(self) -> float:
        if self.duration_s is not None:
            return self.duration_s
        return default_duration_s(self.scenario)


def controller_ecus(controller: str, cal: Calibration | None, speed_m_s: float
                    ) -> list[Ecu]:
    """The controller ECUs of a configuration, from the node table."""
    if controller == "passive":
        return []
    if cal is None:
        raise ValueError(f"controller {controller!r} needs a calibration")
    return [build_ecu(spec, cal, speed_m_s, controller) for spec in NODES
            if spec.ecu is not None and controller in spec.controllers]


class CodecBus:
    """Zero-delay CAN in one process: frames encoded by their sender's codec, decoded
    once, delivered in send order (breadth first) to every ECU that monitors the
    message, like a lossless bus. ``hook`` sees every frame sent. ``keys``: the MACs
    the senders fill (default: the development set, as the HIL's); every node sees the
    same cycle count on a lossless bus, so one freshness manager serves them all and the
    receivers' MAC checks are left to the HIL."""

    def __init__(self, ecus: list[Ecu], hook: FrameHook | None = None, period_ns: int = 0,
                 drops: frozenset[tuple[str, int, str]] = frozenset(),
                 keys: KeyRing | None = None,
                 trips: Mapping[str, int] | None = None) -> None:
        if drops and period_ns <= 0:
            raise ValueError("dropping frames by cycle needs the control period")
        self.ecus = ecus
        self.hook = hook
        self.period_ns = period_ns
        self.drops = drops
        self.keys = keys if keys is not None else random_keys()
        self.freshness = Freshness()
        # every freshness source's trip (a fresh run's: 1; a HIL run's twin: the run's)
        for source in trip_sources(get_database()):
            self.freshness.trips[source] = 1
        self.freshness.trips.update(trips or {})
        self.decoder = Decoder(freshness=self.freshness)
        self._encoders: dict[str, Encoder] = {}
        self._routes: dict[str, list[Ecu]] = {}
        self._queue: deque[tuple[str, Decoded]] = deque()

    def _receivers(self, message: str) -> list[Ecu]:
        r = self._routes.get(message)
        if r is None:
            r = self._routes[message] = [e for e in self.ecus if message in e.health]
        return r

    def send(self, sender: str, message: str, signals: dict[str, Any], now_ns: int) -> None:
        if self.hook is None and not self._receivers(message):
            return  # nobody would see it: skip the codec
        enc = self._encoders.get(sender)
        if enc is None:
            enc = self._encoders[sender] = Encoder(sender, keys=self.keys,
                                                   freshness=self.freshness)
        fid, data = enc.encode(message, signals, strict=False)
        if self.hook is not None:
            self.hook(now_ns, sender, fid, data)
        self._queue.append((sender, self.decoder.decode(fid, data)))

    def deliver(self, now_ns: int) -> None:
        """Deliver every queued frame, and what the ECUs send in answer (sent at
        ``now_ns``, stepped at the instant of its cycle)."""
        t_k = now_ns - now_ns % self.period_ns if self.period_ns else now_ns
        k = t_k // self.period_ns if self.period_ns else 0
        while self._queue:
            sender, d = self._queue.popleft()
            for ecu in self._receivers(d.name):
                if self.drops and (ecu.dbc_node, k, d.name) in self.drops:
                    continue
                # a wheel's own sensor frame goes through its transmit path
                tx = (ecu.own_sensor(d, t_k)  # type: ignore[attr-defined]
                      if ecu.dbc_node == sender else ecu.step([d], t_k))
                for name, signals in tx:
                    self.send(ecu.dbc_node, name, signals, now_ns)

    def give_up(self, before_ns: int) -> None:
        """Step every ECU still waiting for a cycle's input at its give-up instant (the
        earliest first, up to ``before_ns``), delivering what each sends then."""
        while True:
            due = [(d, i) for i, e in enumerate(self.ecus)
                   if (d := e.deadline_ns()) is not None and d < before_ns]
            if not due:
                return
            deadline, i = min(due)
            ecu = self.ecus[i]
            for name, signals in ecu.step([], deadline):
                self.send(ecu.dbc_node, name, signals, deadline)
            self.deliver(deadline)


@dataclass
class SimResult:
    """One offline run: what the plant integrated (:class:`~plant_sim.loop.PlantResult`),
    per-cycle controller timing, the calibration and the controllers' statistics."""

    config: SimConfig
    plant: PlantResult
    cycle_compute_ns: list[int] = field(default_factory=list)
    calibration_version: str | None = None
    apply_delay_s: float = 0.0  # the D_apply the run used
    design_input_delay_s: float | None = None  # the calibration's (None: passive)
    misses: list[tuple[str, int, str]] = field(default_factory=list)  # ECU give-ups
    controller_stats: dict[str, Any] = field(default_factory=dict)  # e.g. clipped fractions

    @property
    def fs_hz(self) -> float:
        return self.plant.fs_hz

    @property
    def delay_warning(self) -> str | None:
        """The one-line warning of a run at another D_apply than its design's (or None)."""
        return delay_warning(self.calibration_version, self.apply_delay_s,
                             self.design_input_delay_s)

    @property
    def t_s(self) -> FloatArray:
        return self.plant.t_s

    @property
    def series(self) -> dict[str, FloatArray]:
        return self.plant.series

    @property
    def road_z_m(self) -> FloatArray:
        return self.plant.road_z_m

    @property
    def bump_stop_steps(self) -> list[int]:
        return self.plant.bump_stop_steps

    @property
    def lift_off_steps(self) -> list[int]:
        return self.plant.lift_off_steps


CycleHook = Callable[[int, VehicleMeasurements, tuple[float, float, float, float]], None]


class InProcessEcus:
    """The ECU side of the plant cycle with every ECU in this process (a
    :class:`plant_sim.cycle.EcuSide`): the sensor ECUs' frames go through ``bus`` to the
    controllers and the wheel ECUs, all at the control instant."""

    def __init__(self, bus: CodecBus, wheels: WheelBank, period_ns: int,
                 clock_ns: Callable[[], int] | None = None,
                 on_cycle: CycleHook | None = None,
                 noise: SensorNoiseSource | None = None) -> None:
        self.bus = bus
        self.wheels = wheels
        self.noise = noise
        self.period_ns = period_ns
        self.clock_ns = clock_ns
        self.on_cycle = on_cycle
        self.compute_ns: list[int] = []
        self.misses: list[tuple[str, int, str]] = []  # (DBC node, cycle, message) given up
        self.sync_cycles = max(get_database().spec("TripSync_BODY").cycle_time_ns
                               // period_ns, 1)
        self._meas: VehicleMeasurements | None = None
        self._t0 = 0

    def send_sensors(self, k: int, sample: Sample) -> None:
        now = k * self.period_ns
        self._meas = meas = measurements(sample, self.noise.row(k) if self.noise else None)
        self.wheels.sense(sample.bump_stop, sample.lift_off)
        self._t0 = self.clock_ns() if self.clock_ns is not None else 0
        if k % self.sync_cycles == 0:  # the sources' trips: at the start, every 500 ms
            for source, trip in sorted(self.bus.freshness.trips.items()):
                self.bus.send(source, sync_message(source), {"TripCounter": trip}, now)
        for sender, name, signals in sensor_frames(meas, k):
            self.bus.send(sender, name, signals, now)

    def actuate(self, k: int) -> Forces:
        now = k * self.period_ns
        self.bus.deliver(now)
        self.bus.give_up(now + self.period_ns)  # only when a frame was dropped
        for ecu in self.bus.ecus:
            if ecu.misses:
                self.misses += [(ecu.dbc_node, c, m) for c, m in ecu.take_misses()]
        self.wheels.gate(now)  # a command gone stale drops to zero force
        if self.clock_ns is not None:
            self.compute_ns.append(self.clock_ns() - self._t0)
        forces = self.wheels.forces()
        if self.on_cycle is not None:
            assert self._meas is not None
            self.on_cycle(k, self._meas, forces)
        return forces


def apply_delay_ticks(cfg: SimConfig, cal: Calibration | None, steps_per_cycle: int) -> int:
    """D_apply in plant ticks: the configured one, else the calibration's (passive: its
    default); ValueError unless tick-aligned and within the control period."""
    delay_s = cfg.apply_delay_s
    if delay_s is None:
        delay_s = cal.apply_delay_s if cal is not None else DEFAULT_APPLY_DELAY_S
    ticks = round(delay_s / cfg.plant_dt_s)
    if abs(ticks * cfg.plant_dt_s - delay_s) > 1e-9:
        raise ValueError(f"apply delay {delay_s * 1e3:g} ms is not a whole number of "
                         f"{cfg.plant_dt_s * 1e3:g} ms plant ticks")
    if ticks > steps_per_cycle:
        raise ValueError("an apply delay longer than one control period is not supported")
    return ticks


def sim_keys(cfg: SimConfig) -> KeyRing:
    """The keys an offline run's frames carry: the key file's, the development set when
    asked for, else a fresh random set in memory (the MACs never change a ride metric)."""
    if cfg.development_keys:
        return development_keys()
    return load_keys(cfg.keys_path) if cfg.keys_path is not None else random_keys()


def keys_label(cfg: SimConfig) -> str:
    """What an offline run's MACs were made with (its JSON's ``keys``)."""
    if cfg.development_keys:
        return "development (public)"
    return f"key file {cfg.keys_path}" if cfg.keys_path is not None else "random (in memory)"


def run_offline(cfg: SimConfig, *, road: Road | None = None,
                progress: Callable[[float], None] | None = None,
                clock_ns: Callable[[], int] | None = None,
                on_cycle: CycleHook | None = None,
                on_frame: FrameHook | None = None) -> SimResult:
    """Run one scenario; ``clock_ns`` (e.g. ``time.perf_counter_ns``) times each control cycle.

    ``on_cycle(k, measurements, forces)`` sees every control cycle's sensor values and
    the forces the wheel ECUs apply; ``on_frame(t_ns, sender, id, data)`` every frame
    sent. A vehicle whose state becomes non-finite (parameters that make the model blow
    up) raises ValueError with the simulated time, instead of letting NaN reach the
    metrics.
    """
    duration = cfg.resolved_duration_s
    plant_params = cfg.plant_params
    road = road or make_road(cfg.scenario, speed_kmh=cfg.speed_kmh, duration_s=duration,
                             seed=cfg.seed, params=plant_params)
    cal = controller_calibration(cfg.controller, cfg.params, cfg.calibration_path)
    period_s = control_period_ns(cal) / 1e9
    steps_per_cycle = round(period_s / cfg.plant_dt_s)
    if abs(steps_per_cycle * cfg.plant_dt_s - period_s) > 1e-9:
        raise ValueError("the control period must be a whole number of plant steps")
    delay_steps = apply_delay_ticks(cfg, cal, steps_per_cycle)
    n_cycles = int(round(duration / period_s))
    loop = PlantLoop(plant_params, road, n_cycles, steps_per_cycle, cfg.plant_dt_s,
                     preview_lookahead_m(cal))
    period_ns = round(period_s * 1e9)
    wheels = WheelBank(cfg.controller, cal.limits if cal else None, period_ns)
    ecus = controller_ecus(cfg.controller, cal, road.speed_m_s)
    bus = CodecBus([*ecus, *wheels.wheels], on_frame, period_ns, frozenset(cfg.misses),
                   sim_keys(cfg), dict(cfg.trips))
    noise = SensorNoiseSource(noise_for(cfg.sensor_noise), cfg.seed, n_cycles)
    side = InProcessEcus(bus, wheels, period_ns, clock_ns, on_cycle, noise)

    def report(k: int) -> None:
        if progress is not None and k % 50 == 0:
            progress((k + 1) * period_s)

    plant = PlantCycle(loop, side, delay_steps).run(report)
    res = SimResult(cfg, plant, side.compute_ns, cal.calibration_version if cal else None,
                    apply_delay_s=delay_steps * cfg.plant_dt_s, misses=side.misses,
                    design_input_delay_s=cal.design_input_delay_s if cal else None)
    for ecu in ecus:
        stats = getattr(ecu, "stats", None)
        if callable(stats):
            res.controller_stats.update(stats())
    return res


class FrameLog:
    """An MCAP log of an offline run's frames (context manager; ``write`` is a FrameHook).

    Log time = simulated send time plus 1 us per earlier frame of the same instant, so
    the file order is the send order for any reader.
    """

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self._t = -1
        self._i = 0

    def write(self, t_ns: int, sender: str, frame_id: int, data: bytes) -> None:
        self._i = self._i + 1 if t_ns == self._t else 0
        self._t = t_ns
        self.writer.write_frame(frame_id, data, log_time_ns=t_ns + 1000 * self._i)

    def __enter__(self) -> FrameLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.writer.close()


def open_frame_log(path: Path, cfg: SimConfig, params_path: str | None = None) -> FrameLog:
    """An MCAP frame log for run ``cfg``; its metadata holds the equivalent lockstep
    :class:`~hil.runtime.config.RunConfig` (what ``fourwics replay`` rebuilds ECUs from)."""
    from hil.mcap_log import CodecFrameDecoder, McapCanWriter

    cal = None if cfg.calibration_path is None else str(cfg.calibration_path)
    run = RunConfig(scenario=cfg.scenario, controller=cfg.controller, speed_kmh=cfg.speed_kmh,
                    keys_path=None if cfg.keys_path is None else str(cfg.keys_path),
                    sensor_noise=cfg.sensor_noise,
                    development_keys=cfg.development_keys,
                    duration_s=cfg.resolved_duration_s, seed=cfg.seed, clock="lockstep",
                    bus="offline", params_path=params_path,
                    calibration_4wics=cal if cfg.controller == "4wics" else None,
                    calibration_centralized=cal if cfg.controller.startswith("centralized")
                    else None)
    meta = {"run_config": run.to_json(), "clock": "offline", "bus": "offline",
            "scenario": cfg.scenario, "controller": cfg.controller, "seed": str(cfg.seed),
            "params_name": cfg.params.name, "params_fingerprint": fingerprint(cfg.params),
            "source": "fourwics sim"}
    path.parent.mkdir(parents=True, exist_ok=True)
    return FrameLog(McapCanWriter(path, metadata=meta, decoder=CodecFrameDecoder()))


def result_metrics(res: SimResult) -> dict[str, Any]:
    """Ride metrics of a run (:func:`hil.analysis.ride.plant_metrics`) with the center's
    clipped fraction."""
    m = plant_metrics(res.plant, bump=res.config.scenario == "bump")
    if "center_clipped_fraction" in res.controller_stats:
        m["center_clipped_fraction"] = res.controller_stats["center_clipped_fraction"]
    return m


def offline_reference(cfg: RunConfig, misses: tuple[tuple[str, int, str], ...] = (),
                      trips: Mapping[str, int] | None = None) -> OfflineTwin:
    """The offline twin of HIL run ``cfg`` (same scenario, seed, calibration and D_apply;
    ``misses``: the run's LET misses, re-simulated): its 50 Hz body samples (the
    BodyImu1/2 values of each t_k as sent, through the codec, named as
    :data:`BODY_SIGNAL_SOURCES`), plant-rate metrics and command and target frames by cycle
    (what the HIL report compares with)."""
    cal = (cfg.calibration_4wics if calibration_kind(cfg.controller) == "4wics"
           else cfg.calibration_centralized)
    sim = SimConfig(scenario=cfg.scenario, controller=cfg.controller, speed_kmh=cfg.speed_kmh,
                    duration_s=cfg.duration_s, seed=cfg.seed, params=load_params(cfg.params_path),
                    calibration_path=Path(cal) if cal else None, misses=misses,
                    keys_path=Path(cfg.keys_path) if cfg.keys_path else None,
                    sensor_noise=cfg.sensor_noise,
                    development_keys=cfg.development_keys,
                    trips=tuple(sorted((trips or {}).items())))
    samples: dict[str, list[float]] = {k: [] for k in BODY_SIGNAL_SOURCES}
    db = get_database()
    compared = {db.spec(m).frame_id: m for m in COMPARED_MESSAGES}
    imu = {db.spec(m).frame_id: m for m in ("BodyImu1", "BodyImu2")}
    frames: dict[str, dict[int, bytes]] = {}
    period_ns = control_period_ns(controller_calibration(cfg.controller, sim.params,
                                                        sim.calibration_path))

    def on_frame(t_ns: int, sender: str, fid: int, data: bytes) -> None:
        name = compared.get(fid)
        if name is not None:
            frames.setdefault(name, {}).setdefault(t_ns // period_ns, data)
        elif fid in imu:  # the body samples as the HIL log holds them: through the codec
            values = decode(fid, data).signals
            for body, (message, signal) in BODY_SIGNAL_SOURCES.items():
                if message == imu[fid]:
                    samples[body].append(float(values[signal]))

    res = run_offline(sim, on_frame=on_frame)
    return OfflineTwin({k: np.asarray(v) for k, v in samples.items()}, result_metrics(res),
                       frames, misses)
