"""In-process co-simulation: the plant at 1 kHz and the very ECU applications of the HIL.

The plant cycle (:class:`plant_sim.cycle.PlantCycle`) with every ECU in this process:
at each control instant ``t_k = k T`` the simulated sensor ECUs (:mod:`hil.rig.sensors`)
send what they sample (the state at ``t_k``, accelerations under the force held during
the previous period, and the road under the front wheels: the preview sensor). Every
frame goes through the codec (encode, then decode: the same quantisation, counters and
CRCs as on the bus) to the ECUs of :mod:`firmware_py.ecu` (center, locals, centralized,
wheels), in send order with zero transport delay: exactly the lockstep HIL. The wheel
ECUs' gated forces act on the plant from ``t_k + transport_delay`` until the next
command. Deterministic for a seed: nothing here reads a clock unless ``clock_ns`` is
given.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from firmware_py.calibration import Calibration
from firmware_py.comm.codec import Decoded, Decoder, Encoder
from firmware_py.comm.keys import development_keys, load_keys
from firmware_py.comm.secoc import Freshness, KeyRing
from firmware_py.ecu import Ecu
from firmware_py.ecu.table import CONTROLLERS as TABLE_CONTROLLERS
from firmware_py.ecu.table import NODES, build_ecu, calibration_kind
from firmware_py.signals import VehicleMeasurements
from hil.analysis.ride import plant_metrics
from hil.rig.calibration import control_period_ns, controller_calibration, preview_lookahead_m
from hil.rig.sensors import measurements, sensor_frames
from hil.rig.wheels import WheelBank
from hil.runtime.config import RunConfig
from plant_sim.cycle import Forces, PlantCycle
from plant_sim.loop import PlantLoop, PlantResult, Sample, default_duration_s
from plant_sim.params import PAPER, VehicleParams, fingerprint, load_params, with_payload
from plant_sim.roads import Road, check_scenario, make_road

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
    transport_delay_s: float = 0.0
    params: VehicleParams = PAPER
    calibration_path: Path | None = None
    payload_kg: float = 0.0
    keys_path: Path | None = None  # SecOC key file (None: the development set)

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
        if self.transport_delay_s < 0:
            raise ValueError(f"transport delay must be >= 0 s, got {self.transport_delay_s}")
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
    """The controller ECUs of a configuration, from the node table (locals wait for their
    cycle's target as in lockstep)."""
    if controller == "passive":
        return []
    if cal is None:
        raise ValueError(f"controller {controller!r} needs a calibration")
    return [build_ecu(spec, cal, speed_m_s, wait_ns=None, controller=controller) for spec in NODES
            if spec.ecu is not None and controller in spec.controllers]


class CodecBus:
    """Zero-delay CAN in one process: frames encoded by their sender's codec, decoded
    once, delivered in send order (breadth first) to every ECU that monitors the
    message, like a lossless bus. ``hook`` sees every frame sent. ``keys``: the MACs
    the senders fill (default: the development set, as the HIL's); every node sees the
    same cycle count on a lossless bus, so one freshness manager serves them all and the
    receivers' MAC checks are left to the HIL."""

    def __init__(self, ecus: list[Ecu], hook: FrameHook | None = None,
                 keys: KeyRing | None = None) -> None:
        self.ecus = ecus
        self.hook = hook
        self.keys = keys if keys is not None else development_keys()
        self.freshness = Freshness()
        self.decoder = Decoder(freshness=self.freshness)
        self._encoders: dict[str, Encoder] = {}
        self._routes: dict[str, list[Ecu]] = {}
        self._queue: deque[Decoded] = deque()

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
        self._queue.append(self.decoder.decode(fid, data))

    def deliver(self, now_ns: int) -> None:
        """Deliver every queued frame, and what the ECUs send in answer, at ``now_ns``."""
        while self._queue:
            d = self._queue.popleft()
            for ecu in self._receivers(d.name):
                for name, signals in ecu.step([d], now_ns):
                    self.send(ecu.dbc_node, name, signals, now_ns)


@dataclass
class SimResult:
    """One offline run: what the plant integrated (:class:`~plant_sim.loop.PlantResult`),
    per-cycle controller timing, the calibration and the controllers' statistics."""

    config: SimConfig
    plant: PlantResult
    cycle_compute_ns: list[int] = field(default_factory=list)
    calibration_version: str | None = None
    controller_stats: dict[str, Any] = field(default_factory=dict)  # e.g. clipped fractions

    @property
    def fs_hz(self) -> float:
        return self.plant.fs_hz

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
                 on_cycle: CycleHook | None = None) -> None:
        self.bus = bus
        self.wheels = wheels
        self.period_ns = period_ns
        self.clock_ns = clock_ns
        self.on_cycle = on_cycle
        self.compute_ns: list[int] = []
        self._meas: VehicleMeasurements | None = None
        self._t0 = 0

    def send_sensors(self, k: int, sample: Sample) -> None:
        now = k * self.period_ns
        self._meas = meas = measurements(sample)
        self.wheels.sense(sample.bump_stop, sample.lift_off)
        self._t0 = self.clock_ns() if self.clock_ns is not None else 0
        for sender, name, signals in sensor_frames(meas, k):
            self.bus.send(sender, name, signals, now)

    def actuate(self, k: int) -> Forces:
        now = k * self.period_ns
        self.bus.deliver(now)
        self.wheels.gate(now)  # a command gone stale drops to zero force
        if self.clock_ns is not None:
            self.compute_ns.append(self.clock_ns() - self._t0)
        forces = self.wheels.forces()
        if self.on_cycle is not None:
            assert self._meas is not None
            self.on_cycle(k, self._meas, forces)
        return forces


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
    delay_steps = round(cfg.transport_delay_s / cfg.plant_dt_s)
    if delay_steps > steps_per_cycle:
        raise ValueError("transport delay longer than one control period is not supported")
    n_cycles = int(round(duration / period_s))
    loop = PlantLoop(plant_params, road, n_cycles, steps_per_cycle, cfg.plant_dt_s,
                     preview_lookahead_m(cal))
    period_ns = round(period_s * 1e9)
    wheels = WheelBank(cfg.controller, cal.limits if cal else None, period_ns)
    ecus = controller_ecus(cfg.controller, cal, road.speed_m_s)
    side = InProcessEcus(CodecBus([*ecus, *wheels.wheels], on_frame, load_keys(cfg.keys_path)),
                         wheels, period_ns, clock_ns, on_cycle)

    def report(k: int) -> None:
        if progress is not None and k % 50 == 0:
            progress((k + 1) * period_s)

    plant = PlantCycle(loop, side, delay_steps).run(report)
    res = SimResult(cfg, plant, side.compute_ns, cal.calibration_version if cal else None)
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


# the BodySensors field of each body signal of the HIL report
OFFLINE_FIELDS: dict[str, str] = {
    "heave": "acc_z_m_s2",
    "lateral": "acc_y_m_s2",
    "driver": "driver_acc_z_m_s2",
    "pitch": "pitch_acc_rad_s2",
    "roll": "roll_acc_rad_s2",
    "yaw": "yaw_acc_rad_s2",
}


def offline_reference(cfg: RunConfig, transport_delay_s: float = 0.0
                      ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The offline twin of HIL run ``cfg`` (``transport_delay_s`` between the sensors and the
    forces): its 50 Hz body samples (values at each t_k, named as
    :data:`OFFLINE_FIELDS`) and plant-rate metrics (what the HIL
    report compares with)."""
    cal = (cfg.calibration_4wics if calibration_kind(cfg.controller) == "4wics"
           else cfg.calibration_centralized)
    sim = SimConfig(scenario=cfg.scenario, controller=cfg.controller, speed_kmh=cfg.speed_kmh,
                    duration_s=cfg.duration_s, seed=cfg.seed, params=load_params(cfg.params_path),
                    calibration_path=Path(cal) if cal else None,
                    transport_delay_s=transport_delay_s)
    samples: dict[str, list[float]] = {k: [] for k in OFFLINE_FIELDS}

    def on_cycle(k: int, meas: Any, forces: Any) -> None:
        for name, fld in OFFLINE_FIELDS.items():
            samples[name].append(getattr(meas.body, fld))

    res = run_offline(sim, on_cycle=on_cycle)
    plant_rate = result_metrics(res)
    return {k: np.asarray(v) for k, v in samples.items()}, plant_rate
