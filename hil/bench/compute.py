"""Compute-time benchmark of the controllers on real measurement data (paper Sect. 4.3).

Procedure: record the measurements of every control cycle of an offline C-road run
with 4WICS (:func:`record_measurements`), then replay them through fresh controller
instances and time each step with ``time.perf_counter_ns``:

* ``center_us``: one center-layer round (:class:`CenterLayer.update`).
* ``local_us``: one local layer (the front-right one; ``local_per_wheel_us`` has all).
* ``locals_sequential_us``: the four local layers one after the other in one process.
* ``locals_parallel_us``: the four local layers in four worker processes (each pinned to
  core ``i mod cpu_count``) released together by a barrier every cycle; per cycle the
  span from the first worker's start to the last worker's end (timestamps of the
  system-wide monotonic clock). On a machine with fewer cores than workers this
  includes waiting for a core: it is measured, not idealised.
* ``locals_parallel_sync_us``: the same cycle seen by the coordinating process, barrier
  release to barrier completion: what a parallel round really costs here including the
  synchronisation.
* ``locals_ideal_parallel_us``: per cycle ``max_i(local_i)`` from the individually
  timed locals: the parallel time with one free core per wheel and no sync cost.
* ``centralized_us``: one step of the centralized LQG (same measurements).
* ``hierarchical_us``: one whole 4WICS cycle in one process
  (:class:`HierarchicalController.update`: the control math of one cycle, without the
  codec and the ECUs' gates that the offline runner adds).

Medians (and p99) over the cycles, in microseconds. The ratios put
``center + locals`` over ``centralized`` next to the paper's 5.8 ms / 19.8 ms (a 70.6 %
reduction, MATLAB). The offline runner speed (wall time of 60 s of simulated C-road
with 4WICS, in process), the share of the 20 ms period one 4WICS cycle takes and the
codec's time per frame on its plan and on cantools (``codec``, :mod:`hil.bench.codec`)
are reported with their targets. This module reads clocks and starts processes; firmware never does.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import platform
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from firmware_py.calibration import Calibration, LocalCalibration
from firmware_py.controllers.center_layer import CenterInputs, CenterLayer, CenterOutputs
from firmware_py.controllers.centralized import CentralInputs, CentralizedController
from firmware_py.controllers.local_layer import LocalInputs, LocalLayer
from firmware_py.signals import WHEELS, LocalReport, VehicleMeasurements
from hil.analysis.stats import median, percentile
from hil.bench.build import build_info
from hil.bench.codec import PLAN_TARGET_US, RATIO_TARGET, codec_frame_bench
from hil.bench.profile import profile_runner, profile_sim_process, sim_process_wall
from hil.bench.sweep import FULL_GRID, timed_sweep
from hil.rig.calibration import control_period_ns, controller_calibration
from hil.sim.offline import SimConfig, run_offline
from plant_sim.params import PAPER, VehicleParams

PAPER_4WICS_MS = 1.163 / 200 * 1e3  # paper Sect. 4.3: 200 cycles in 1.163 s (MATLAB)
PAPER_TRADITIONAL_MS = 3.954 / 200 * 1e3  # and 3.954 s for the traditional control
PAPER_REDUCTION_PERCENT = 70.6
RUNNER_TARGET_S = 0.6  # 60 s of simulated C-road with 4WICS: 100x real time
SIM_PROCESS_TARGET_S = 1.5  # the same as a whole ``fourwics sim`` process (start-up too)
SWEEP_TARGET_S = 60.0  # the 200-case sweep benchmark with 2 workers
CYCLE_TARGET_PERCENT = 1.0  # one 4WICS cycle as a share of the 20 ms control period
BARRIER_TIMEOUT_S = 30.0


def _median_p99(ns: Sequence[int | float]) -> tuple[float, float]:
    """Median and p99 (us) of per-cycle times in ns."""
    p50, p99 = percentile(ns, 50, 1e-3), percentile(ns, 99, 1e-3)
    if p50 is None or p99 is None:
        raise ValueError("no timing samples")
    return p50, p99



class HierarchicalController:
    """The control math of one 4WICS cycle in one process: the center layer plus four local
    layers, without the ECUs around them (no codec, gates or limits). The wiring mirrors
    the bus: the center uses the reports of the previous round (they arrive after its
    targets), and each local uses this round's target."""

    def __init__(self, cal: Calibration, speed_m_s: float) -> None:
        if cal.kind != "4wics" or cal.center is None or cal.locals is None:
            raise ValueError(f"4WICS needs a '4wics' calibration, got {cal.kind!r}")
        self.center = CenterLayer(cal.center, speed_m_s, cal.control_period_s)
        self.locals = tuple(LocalLayer(lc) for lc in cal.locals)
        self.reports: tuple[LocalReport | None, ...] = (None,) * 4
        self.last_center: CenterOutputs | None = None

    def reset(self) -> None:
        self.center.reset()
        for loc in self.locals:
            loc.reset()
        self.reports = (None,) * 4
        self.last_center = None

    def update(self, meas: VehicleMeasurements, now_ns: int) -> tuple[float, float, float, float]:
        r = self.reports
        out = self.center.update(CenterInputs(meas.preview, (r[0], r[1], r[2], r[3])), now_ns)
        self.last_center = out
        tz, ty = out.target_z_m_s2, out.target_y_m_s2
        forces = []
        reports = []
        for i, loc in enumerate(self.locals):
            lo = loc.update(LocalInputs(tz[i], ty[i], meas.wheels[i]), now_ns)
            forces.append(lo.force_N)
            reports.append(lo.report)
        self.reports = tuple(reports)
        return (forces[0], forces[1], forces[2], forces[3])


@dataclass(frozen=True)
class Recording:
    """Per-cycle measurements of an offline run and the run's controller setup."""

    measurements: tuple[VehicleMeasurements, ...]
    speed_m_s: float
    period_ns: int
    cal_4wics: Calibration
    cal_centralized: Calibration


def record_measurements(cycles: int, seed: int = 0, params: VehicleParams = PAPER,
                        scenario: str = "c-road") -> Recording:
    """Run ``cycles`` control cycles of ``scenario`` with 4WICS and keep every measurement."""
    if cycles < 1:
        raise ValueError(f"cycles must be >= 1, got {cycles}")
    speed_kmh = 60.0
    period_s = control_period_ns(controller_calibration("4wics", params)) / 1e9
    cfg = SimConfig(scenario=scenario, controller="4wics", speed_kmh=speed_kmh,
                    duration_s=cycles * period_s, seed=seed, params=params)
    rec: list[VehicleMeasurements] = []
    run_offline(cfg, on_cycle=lambda k, m, f: rec.append(m))
    speed = speed_kmh / 3.6
    cal4 = controller_calibration("4wics", params)
    calc = controller_calibration("centralized", params)
    assert cal4 is not None and calc is not None
    return Recording(tuple(rec[:cycles]), speed, cal4.control_period_ns, cal4, calc)


@dataclass
class LayerTimings:
    """Raw per-cycle times (ns) of the in-process replay."""

    center_ns: list[int]
    local_ns: list[list[int]]  # [wheel][cycle]
    sequential_ns: list[int]
    centralized_ns: list[int]
    hierarchical_ns: list[int]
    local_inputs: list[list[LocalInputs]]  # [wheel][cycle], for the parallel replay


def time_layers(rec: Recording) -> LayerTimings:
    """Replay the recording through the controllers, timing every step (one process)."""
    cal = rec.cal_4wics
    assert cal.center is not None and cal.locals is not None
    center = CenterLayer(cal.center, rec.speed_m_s, cal.control_period_s)
    timed = [LocalLayer(lc) for lc in cal.locals]  # timed one by one
    block = [LocalLayer(lc) for lc in cal.locals]  # timed as one sequence
    central_lti = rec.cal_centralized.centralized
    assert central_lti is not None
    central = CentralizedController(central_lti, rec.cal_centralized.limits)
    whole = HierarchicalController(cal, rec.speed_m_s)
    clock = time.perf_counter_ns
    out = LayerTimings([], [[], [], [], []], [], [], [], [[], [], [], []])
    reports: tuple[LocalReport | None, ...] = (None,) * 4
    for k, m in enumerate(rec.measurements):
        now = k * rec.period_ns
        cin = CenterInputs(m.preview, (reports[0], reports[1], reports[2], reports[3]))
        t0 = clock()
        co = center.update(cin, now)
        out.center_ns.append(clock() - t0)
        inputs = [LocalInputs(co.target_z_m_s2[i], co.target_y_m_s2[i], m.wheels[i])
                  for i in range(4)]
        new_reports = []
        for i, loc in enumerate(timed):
            t0 = clock()
            lo = loc.update(inputs[i], now)
            out.local_ns[i].append(clock() - t0)
            new_reports.append(lo.report)
            out.local_inputs[i].append(inputs[i])
        reports = tuple(new_reports)
        b0, b1, b2, b3 = block
        i0, i1, i2, i3 = inputs
        t0 = clock()
        b0.update(i0, now)
        b1.update(i1, now)
        b2.update(i2, now)
        b3.update(i3, now)
        out.sequential_ns.append(clock() - t0)
        central_in = CentralInputs(m.wheels, m.body)
        t0 = clock()
        central.update(central_in, now)
        out.centralized_ns.append(clock() - t0)
        t0 = clock()
        whole.update(m, now)
        out.hierarchical_ns.append(clock() - t0)
    return out


def _parallel_worker(index: int, cal: LocalCalibration,
                     inputs: list[LocalInputs], barrier: Any, results: Any, cpu: int) -> None:
    """One wheel's local layer in its own process, one step per barrier round."""
    try:
        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {cpu})
    except OSError:
        pass  # pinning is best effort
    loc = LocalLayer(cal)
    clock = time.perf_counter_ns
    starts: list[int] = []
    ends: list[int] = []
    try:
        for k, inp in enumerate(inputs):
            barrier.wait(BARRIER_TIMEOUT_S)
            t0 = clock()
            loc.update(inp, k)
            t1 = clock()
            starts.append(t0)
            ends.append(t1)
            barrier.wait(BARRIER_TIMEOUT_S)
    except threading.BrokenBarrierError:
        results.put((index, None, None))
        return
    results.put((index, starts, ends))


def time_parallel_locals(rec: Recording, local_inputs: list[list[LocalInputs]]
                         ) -> tuple[list[int], list[int], dict[str, Any]]:
    """Four worker processes, one local each, barrier per cycle.

    Returns per-cycle ``(span_ns, sync_ns, info)``: span = last end - first start over the
    workers' own timestamps, sync = the coordinator's barrier-to-barrier time.
    """
    cal = rec.cal_4wics
    assert cal.locals is not None
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    ctx: Any = mp.get_context(method)
    ncpu = os.cpu_count() or 1
    barrier = ctx.Barrier(5)
    results = ctx.Queue()
    procs = [ctx.Process(target=_parallel_worker,
                         args=(i, cal.locals[i], local_inputs[i], barrier, results,
                               i % ncpu), daemon=True)
             for i in range(4)]
    for p in procs:
        p.start()
    clock = time.perf_counter_ns
    sync: list[int] = []
    try:
        for _ in range(len(local_inputs[0])):
            barrier.wait(BARRIER_TIMEOUT_S)
            t0 = clock()
            barrier.wait(BARRIER_TIMEOUT_S)
            sync.append(clock() - t0)
        got = [results.get(timeout=BARRIER_TIMEOUT_S) for _ in range(4)]
    except threading.BrokenBarrierError as exc:
        raise RuntimeError("parallel benchmark workers did not keep up (barrier broken)"
                           ) from exc
    finally:
        for p in procs:
            p.join(timeout=BARRIER_TIMEOUT_S)
            if p.is_alive():
                p.terminate()
    by_index = {i: (s, e) for i, s, e in got}
    if any(v[0] is None for v in by_index.values()):
        raise RuntimeError("a parallel benchmark worker failed")
    starts = [by_index[i][0] for i in range(4)]
    ends = [by_index[i][1] for i in range(4)]
    span = [max(ends[i][k] for i in range(4)) - min(starts[i][k] for i in range(4))
            for k in range(len(sync))]
    info = {"workers": 4, "start_method": method, "cpu_count": ncpu,
            "pinned_cpus": [i % ncpu for i in range(4)]}
    return span, sync, info


def runner_wall_times(repeats: int = 3, seed: int = 0,
                      on_step: Callable[[str], None] | None = None) -> list[float]:
    """Wall time (s) of 60 s of simulated C-road with 4WICS, ``repeats`` runs (after a
    0.2 s run that makes the imports a run makes at first use: scipy)."""
    if repeats > 0:
        run_offline(SimConfig(scenario="c-road", controller="4wics", duration_s=0.2,
                              seed=seed))
    walls = []
    for i in range(repeats):
        if on_step is not None:
            on_step(f"runner speed {i + 1}/{repeats}")
        t0 = time.perf_counter()
        run_offline(SimConfig(scenario="c-road", controller="4wics", duration_s=60.0, seed=seed))
        walls.append(time.perf_counter() - t0)
    return walls


def bench_steps(parallel: bool = True, runner_repeats: int = 3, codec_rounds: int = 30,
                sim_repeats: int = 0, sweep_workers: int = 0, profile: bool = False) -> int:
    """How many times :func:`run_bench` calls ``on_step`` (for a progress bar)."""
    return (2 + int(parallel) + runner_repeats + int(codec_rounds > 0) + sim_repeats
            + int(sweep_workers > 0) + 2 * int(profile))


def run_bench(cycles: int = 2000, *, parallel: bool = True, runner_repeats: int = 3,
              seed: int = 0, on_step: Callable[[str], None] | None = None,
              codec_rounds: int = 30, sim_repeats: int = 0, sweep_workers: int = 0,
              profile: bool = False) -> dict[str, Any]:
    """The whole benchmark as a JSON-ready dict (see the module docstring).

    ``on_step(label)`` is called before each of the :func:`bench_steps` phases;
    ``codec_rounds`` samples per message for the codec figures (0: skip them);
    ``sim_repeats`` whole ``fourwics sim`` processes (60 s C-road, 4WICS) for their
    median wall time (0: skip); ``sweep_workers`` > 0 times the 200-case sweep with that
    many workers (minutes); ``profile`` adds where the time goes
    (:mod:`hil.bench.profile`).
    """
    step = on_step or (lambda label: None)
    step("recording measurements")
    rec = record_measurements(cycles, seed=seed)
    step("timing the layers")
    lt = time_layers(rec)
    out: dict[str, Any] = {"format": "fourwics-bench", "cycles": len(rec.measurements)}

    def put(key: str, ns: Sequence[int | float]) -> None:
        out[f"{key}_us"], out[f"{key}_p99_us"] = _median_p99(ns)

    put("center", lt.center_ns)
    put("local", lt.local_ns[0])
    out["local_per_wheel_us"] = {w: _median_p99(lt.local_ns[i])[0] for i, w in enumerate(WHEELS)}
    put("locals_sequential", lt.sequential_ns)
    ideal = [max(lt.local_ns[i][k] for i in range(4)) for k in range(len(lt.center_ns))]
    put("locals_ideal_parallel", ideal)
    if parallel:
        step("four locals in parallel")
        span, sync, info = time_parallel_locals(rec, lt.local_inputs)
        put("locals_parallel", span)
        put("locals_parallel_sync", sync)
        out["parallel"] = info
    else:
        out["locals_parallel_us"] = out["locals_parallel_p99_us"] = None
        out["parallel"] = {"workers": 0, "note": "skipped (--no-parallel)"}
    put("centralized", lt.centralized_ns)
    put("hierarchical", lt.hierarchical_ns)
    cen = out["centralized_us"]

    def ratio(locals_us: float | None) -> float | None:
        return None if locals_us is None else (out["center_us"] + locals_us) / cen

    out["ratio_4wics_to_centralized"] = ratio(out["locals_parallel_us"])
    out["ratio_4wics_sequential_to_centralized"] = ratio(out["locals_sequential_us"])
    out["ratio_4wics_ideal_parallel_to_centralized"] = ratio(out["locals_ideal_parallel_us"])
    out["ratio_4wics_parallel_sync_to_centralized"] = ratio(out.get("locals_parallel_sync_us"))
    out["reduction_percent"] = {
        k: None if out[f"ratio_4wics{s}_to_centralized"] is None
        else (1.0 - out[f"ratio_4wics{s}_to_centralized"]) * 100.0
        for k, s in (("parallel", ""), ("sequential", "_sequential"),
                     ("ideal_parallel", "_ideal_parallel"), ("parallel_sync", "_parallel_sync"))}
    out["paper"] = {"4wics_ms_per_cycle": PAPER_4WICS_MS,
                    "traditional_ms_per_cycle": PAPER_TRADITIONAL_MS,
                    "ratio": PAPER_4WICS_MS / PAPER_TRADITIONAL_MS,
                    "reduction_percent": PAPER_REDUCTION_PERCENT,
                    "note": "MATLAB, 200 cycles (Sect. 4.3)"}
    period_us = rec.period_ns / 1e3
    out["cycle_share_of_period_percent"] = out["hierarchical_us"] / period_us * 100.0
    walls = runner_wall_times(runner_repeats, seed, step) if runner_repeats > 0 else []
    out["runner_60s_c_road_4wics_wall_s"] = median(walls) if walls else None
    out["runner_wall_s_all"] = walls
    if codec_rounds > 0:
        step("codec, plan against cantools")
        out["codec"] = codec_frame_bench(codec_rounds)
    sims = []
    for i in range(sim_repeats):
        step(f"fourwics sim process {i + 1}/{sim_repeats}")
        sims += sim_process_wall(1)
    out["sim_process_60s_c_road_4wics_wall_s"] = median(sims) if sims else None
    out["sim_process_wall_s_all"] = sims
    sweep = None
    if sweep_workers > 0:
        step(f"200-case sweep, {sweep_workers} workers")
        sweep = out["sweep_200"] = timed_sweep(FULL_GRID, sweep_workers)
    if profile:
        step("profile of the in-process run")
        runner_profile = profile_runner(seed=seed)
        step("profile of the fourwics sim process")
        out["profile"] = {"runner": runner_profile, "sim_process": profile_sim_process()}
    codec_figures = out.get("codec")
    out["targets"] = {
        "runner_60s_at_100x_real_time": {
            "measured": out["runner_60s_c_road_4wics_wall_s"], "threshold": "<= 0.6 s",
            "pass": None if not walls else out["runner_60s_c_road_4wics_wall_s"]
            <= RUNNER_TARGET_S},
        "codec_frame_3us_and_0.3x_cantools": {
            "measured": None if codec_figures is None else codec_figures["plan_us"],
            "threshold": f"<= {PLAN_TARGET_US:g} us and <= {RATIO_TARGET:g} x cantools",
            "pass": None if codec_figures is None else bool(
                codec_figures["plan_us"] <= PLAN_TARGET_US
                and codec_figures["ratio"] <= RATIO_TARGET)},
        "sim_process_60s_within_1.5s": {
            "measured": out["sim_process_60s_c_road_4wics_wall_s"], "threshold": "<= 1.5 s",
            "pass": None if not sims else out["sim_process_60s_c_road_4wics_wall_s"]
            <= SIM_PROCESS_TARGET_S},
        "sweep_200_within_60s": {
            "measured": None if sweep is None else sweep["wall_s"],
            "threshold": f"<= {SWEEP_TARGET_S:g} s with 2 workers",
            "pass": None if sweep is None or sweep_workers != 2 else sweep["wall_s"]
            <= SWEEP_TARGET_S},
        "cycle_under_1_percent_of_period": {
            "measured": out["cycle_share_of_period_percent"], "threshold": "< 1 %",
            "pass": out["cycle_share_of_period_percent"] < CYCLE_TARGET_PERCENT},
    }
    out["environment"] = {"python": sys.version.split()[0], "implementation":
                          platform.python_implementation(), "machine": platform.machine(),
                          "cpu_count": os.cpu_count(),
                          "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg")
                          else None}
    out["build"] = build_info()
    out["definitions"] = DEFINITIONS
    return out


DEFINITIONS = {
    "center_us": "one center-layer round (median over cycles)",
    "local_us": "one local layer (FR, H-infinity, 7 states)",
    "locals_sequential_us": "the four local layers one after another in one process",
    "locals_parallel_us": "four worker processes released by one barrier per cycle: first "
                          "start to last end (includes waiting for a core when cores < 4)",
    "locals_parallel_sync_us": "the parallel round seen by the coordinator, barrier to "
                               "barrier (includes the synchronisation cost)",
    "locals_ideal_parallel_us": "max over wheels of the individually timed locals per "
                                "cycle: one free core per wheel, no sync cost",
    "centralized_us": "one step of the centralized LQG (24 states, 20 measurements)",
    "hierarchical_us": "one whole 4WICS cycle in one process (center + four locals + glue)",
    "ratio_4wics_to_centralized": "(center_us + locals_parallel_us) / centralized_us",
    "codec.plan_us": "one frame encoded (range policy, counter, CRC) and decoded (CRC, "
                     "counter and range checks) by the codec on its compiled plan, median per "
                     "message averaged over every DBC message",
    "codec.cantools_us": "the same through cantools' encode/decode (the reference engine), "
                         "same run",
    "runner_60s_c_road_4wics_wall_s": "60 s of ISO C with 4WICS, offline runner in this "
                                      "process (DBC loaded), median of the runs",
    "sim_process_60s_c_road_4wics_wall_s": "the same as a whole `fourwics sim --json` "
                                           "process (interpreter, imports, DBC, run, "
                                           "metrics, report), median of the runs",
    "sweep_200.wall_s": "the 200-case sweep benchmark (fourwics bench-sweep's grid, 20 s "
                        "cases, results written) with the given workers",
    "build": "which build of the hot modules ran (pure Python or compiled)",
}
