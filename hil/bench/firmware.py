"""``fourwics firmware bench``: step time, peak memory and bundle size of a controller node.

Per control cycle (20 ms of ECU time) every 20 ms message the node receives arrives once
(random physical values within the DBC ranges, the cycle's ``CycleIndex``, as decoded
frames: the codec is not timed), each handed to ``ecu.step`` on its own; the cycle's
step time is the sum of those calls. Reported over ``steps`` cycles: median, p99 and
worst case (us; :func:`hil.analysis.stats.percentile`, linear interpolation), in wall
time (``perf_counter_ns``) and in thread CPU time. Peak
memory: tracemalloc's peak while stepping 2,000 cycles (after construction) and for
building the ECU. Bundle size: the ``.pyz`` that ``fourwics firmware build`` writes.
Local nodes also run the portable core under MicroPython (WebAssembly, when Node and
the npm package are there): step count, time and equality with CPython's outputs.
"""

from __future__ import annotations

import gc
import random
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

from firmware_py.comm.codec import Decoded, DecodeStatus, get_database
from firmware_py.ecu import Ecu
from firmware_py.ecu.table import build_ecu, node
from hil.analysis.stats import percentile
from hil.deploy.build import build_bundle
from hil.rig.calibration import controller_calibration
from plant_sim.params import PAPER

CYCLE_NS = 20_000_000
MEMORY_CYCLES = 2000
MPY_STEPS = 10_000
TARGET_WORST_LOCAL_US = 200.0
TARGET_BUNDLE_BYTES = 1024 * 1024


def _ecu(name: str) -> Ecu:
    spec = node(name)
    cal = controller_calibration(spec.controllers[0], PAPER)
    assert cal is not None
    return build_ecu(spec, cal, cal.design_speed_m_s, spec.controllers[0])


class _Frames:
    """Random decoded frames of the node's 20 ms messages, one set per cycle."""

    def __init__(self, ecu: Ecu, seed: int) -> None:
        db = get_database()
        self.rng = random.Random(seed)
        self.specs = [db.spec(n) for n in ecu.rx_messages if db.spec(n).cycle_time_ns == CYCLE_NS]
        self.counters = {s.name: 0 for s in self.specs}
        # trigger last: its partners are there when it arrives (the common order)
        trig = getattr(ecu, "trigger", "")
        self.specs.sort(key=lambda s: s.name == trig)

    def cycle(self, k: int) -> list[Decoded]:
        out = []
        for s in self.specs:
            sig: dict[str, float | int] = {}
            for g in s.signals:
                if g.name in ("CRC", "AliveCounter"):
                    continue
                if g.name == "CycleIndex":
                    sig[g.name] = k % 16
                elif g.scale == 1 and g.length_bits <= 8:
                    sig[g.name] = self.rng.randint(int(g.minimum), int(g.maximum))
                else:
                    sig[g.name] = self.rng.uniform(g.minimum, g.maximum)
            c = self.counters[s.name]
            self.counters[s.name] = (c + 1) % 16
            out.append(Decoded(s.name, s.frame_id, DecodeStatus.OK, sig, c))
        return out


def _us(ns: list[int], q: float) -> float:
    """The ``q``-th percentile of ``ns`` in us, rounded to 0.1 us."""
    value = percentile(ns, q, 1e-3)
    assert value is not None
    return round(value, 1)


def step_times(name: str, steps: int, seed: int = 0, cpu: bool = False) -> list[int]:
    """Per-cycle step time (ns) of node ``name`` over ``steps`` random cycles (``cpu``:
    this thread's CPU time, which leaves out time the OS gave other processes)."""
    ecu = _ecu(name)
    frames = _Frames(ecu, seed)
    clock = time.thread_time_ns if cpu else time.perf_counter_ns
    out = []
    gc_was = gc.isenabled()
    gc.disable()  # as the realtime nodes run (gc frozen); collected between chunks
    try:
        for k in range(steps):
            now = k * CYCLE_NS
            total = 0
            for d in frames.cycle(k):
                t0 = clock()
                ecu.step([d], now)
                total += clock() - t0
            out.append(total)
            if k % 1000 == 999:
                gc.collect()
    finally:
        if gc_was:
            gc.enable()
    return out


def peak_memory(name: str, seed: int = 0) -> dict[str, int]:
    """tracemalloc peaks (bytes): building the ECU, and stepping ``MEMORY_CYCLES`` cycles."""
    frames_src = _Frames(_ecu(name), seed)
    pre = [frames_src.cycle(k) for k in range(MEMORY_CYCLES)]
    tracemalloc.start()
    try:
        ecu = _ecu(name)
        _, build_peak = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        base, _ = tracemalloc.get_traced_memory()
        for k, frames in enumerate(pre):
            for d in frames:
                ecu.step([d], k * CYCLE_NS)
        _, step_peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return {"build_peak_bytes": build_peak, "step_peak_bytes": step_peak - base}


def micropython_figures(name: str) -> dict[str, Any]:
    """The portable core under MicroPython on ``MPY_STEPS`` golden-style steps."""
    from hil.deploy.micropython import (
        build_micropython,
        compare,
        golden_inputs,
        local_ecu,
        run_cpython,
        run_micropython,
    )

    with tempfile.TemporaryDirectory(prefix="fourwics-mpy-bench-") as tmp:
        res = build_micropython(name, tmp, steps=1000)
        ecu = local_ecu(name)
        inputs = golden_inputs(ecu.wheel, MPY_STEPS, seed=1)
        expected = run_cpython(ecu, inputs)
        try:
            got, stats = run_micropython(res.package_dir, inputs, Path(tmp) / "run")
        except RuntimeError as exc:
            return {"available": False, "reason": str(exc)}
    diffs = compare(expected, got, rel=1e-5)
    return {"available": True, "implementation": stats.get("implementation"),
            "steps": stats["steps"],
            "step_time_total_ms": stats["step_us_total"] / 1e3,
            "step_time_mean_us": stats["step_us_total"] / max(stats["steps"], 1),
            "step_time_max_us": stats["step_us_max"],
            "wall_s": round(stats["wall_s"], 3),
            "outputs_equal_cpython_1e-5": not diffs, "differences": diffs[:5]}


def bench_node(name: str, steps: int = 100_000, seed: int = 0) -> dict[str, Any]:
    """All the figures of node ``name`` (see the module doc)."""
    times = step_times(name, steps, seed)
    cpu = step_times(name, steps, seed, cpu=True)
    with tempfile.TemporaryDirectory(prefix="fourwics-bundle-bench-") as tmp:
        size = build_bundle(name, tmp).size_bytes
    out: dict[str, Any] = {
        "node": name,
        "cycles": steps,
        "step_median_us": _us(times, 50),
        "step_p99_us": _us(times, 99),
        "step_worst_us": _us(times, 100),
        # the same cycles timed in thread CPU time: without preemption by other processes
        "step_cpu_median_us": _us(cpu, 50),
        "step_cpu_p99_us": _us(cpu, 99),
        "step_cpu_worst_us": _us(cpu, 100),
        **peak_memory(name, seed),
        "bundle_bytes": size,
        "bundle_below_1_MiB": size < TARGET_BUNDLE_BYTES,
    }
    if node(name).wheel is not None:
        out["worst_below_200_us"] = out["step_worst_us"] < TARGET_WORST_LOCAL_US
        out["cpu_worst_below_200_us"] = out["step_cpu_worst_us"] < TARGET_WORST_LOCAL_US
        out["micropython"] = micropython_figures(name)
    return out
