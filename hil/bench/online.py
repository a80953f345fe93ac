"""Online-redesign benchmark (paper Sect. 4.3): rounds in which every layer re-derives its
models and gains for a new sprung-mass estimate (:mod:`design.online`).

In each of ``rounds`` rounds (default 200, the paper's count) the sprung-mass estimate
changes (a sweep of +/- 20 % around Table 1's 730 kg) and

* the center rebuilds ``m_ci``, the force split and its discretised reference model,
* each local its quarter car, discretisation and Riccati solutions (LQG at the rear,
  H-infinity at a fixed gamma at the front),
* the centralized controller the same LQG work on the full 20-state model.

Everything is timed with ``time.perf_counter_ns`` in freshly spawned processes whose BLAS
runs one thread (``OPENBLAS_NUM_THREADS=1`` etc.): on a shared two-core machine BLAS's
worker threads contend and inflate these small solves several times. Reported (JSON key
``online``): medians per round in microseconds, ``ratio_parallel = (center + slowest
local) / centralized``, ``ratio_sequential = (center + four locals) / centralized``, and a
measured run with the four locals in four processes released together each round
(``locals_parallel_measured_us``: first start to last end), next to the paper's 1.163 s
(4WICS) and 3.954 s (traditional) for 200 rounds (MATLAB).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import statistics
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

PAPER_4WICS_S = 1.163
PAPER_TRADITIONAL_S = 3.954
PAPER_ROUNDS = 200
THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
TIMEOUT_S = 120.0


@contextmanager
def _single_thread_blas() -> Iterator[None]:
    """Children spawned inside inherit one-thread BLAS settings."""
    old = {k: os.environ.get(k) for k in THREAD_ENV}
    for k in THREAD_ENV:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _setup(rounds: int) -> tuple[Any, list[Any], list[str], list[float]]:
    from design.calibrate import DesignSettings
    from design.online import mass_estimates
    from plant_sim.params import PAPER

    s = DesignSettings()
    strategies = [s.front_strategy] * 2 + [s.rear_strategy] * 2
    return s, [], strategies, mass_estimates(PAPER, rounds)


def _time_sequential(rounds: int, results: Any) -> None:
    """Child: every layer's round, timed one after the other, for each mass estimate."""
    from design.online import (
        center_round,
        centralized_round,
        local_round,
        quarter_cars,
        with_mass,
    )
    from plant_sim.params import PAPER

    s, _, strategies, masses = _setup(rounds)
    clock = time.perf_counter_ns
    center, central = [], []
    local: list[list[int]] = [[], [], [], []]
    for m in masses:
        p = with_mass(PAPER, m)
        t0 = clock()
        center_round(p, s.control_period_s, s.reference, s.design_speed_m_s)
        center.append(clock() - t0)
        qcs = quarter_cars(p)
        for i in range(4):
            lw = s.local_front if (i < 2 and s.local_front is not None) else s.local
            t0 = clock()
            local_round(qcs[i], lw, s.control_period_s, strategies[i])
            local[i].append(clock() - t0)
        t0 = clock()
        centralized_round(p, s.central, s.control_period_s)
        central.append(clock() - t0)
    results.put((center, local, central))


def _parallel_local(index: int, rounds: int, barrier: Any, results: Any) -> None:
    """Child: one wheel's local rounds, one per barrier release."""
    from design.online import local_round, quarter_cars, with_mass
    from plant_sim.params import PAPER

    s, _, strategies, masses = _setup(rounds)
    lw = s.local_front if (index < 2 and s.local_front is not None) else s.local
    local_round(quarter_cars(PAPER)[index], lw, s.control_period_s, strategies[index])  # warm
    clock = time.perf_counter_ns
    starts, ends = [], []
    try:
        for m in masses:
            barrier.wait(TIMEOUT_S)
            t0 = clock()
            local_round(quarter_cars(with_mass(PAPER, m))[index], lw, s.control_period_s,
                        strategies[index])
            ends.append(clock())
            starts.append(t0)
            barrier.wait(TIMEOUT_S)
    except threading.BrokenBarrierError:
        results.put((index, None, None))
        return
    results.put((index, starts, ends))


def _median_us(ns: Sequence[int]) -> float:
    return statistics.median(ns) / 1e3


def run_online_bench(rounds: int = PAPER_ROUNDS, parallel: bool = True) -> dict[str, Any]:
    """The ``online`` section of the benchmark JSON (see the module docstring)."""
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    ctx: Any = mp.get_context("spawn")
    with _single_thread_blas():
        q = ctx.Queue()
        proc = ctx.Process(target=_time_sequential, args=(rounds, q), daemon=True)
        proc.start()
        center, local, central = q.get(timeout=TIMEOUT_S * 10)
        proc.join(TIMEOUT_S)
        span: list[int] = []
        if parallel:
            barrier = ctx.Barrier(5)
            q2 = ctx.Queue()
            procs = [ctx.Process(target=_parallel_local, args=(i, rounds, barrier, q2),
                                 daemon=True) for i in range(4)]
            for p in procs:
                p.start()
            try:
                for _ in range(rounds):
                    barrier.wait(TIMEOUT_S)
                    barrier.wait(TIMEOUT_S)
                got = [q2.get(timeout=TIMEOUT_S) for _ in range(4)]
            finally:
                for p in procs:
                    p.join(TIMEOUT_S)
                    if p.is_alive():
                        p.terminate()
            by = {i: (s, e) for i, s, e in got}
            if any(v[0] is None for v in by.values()):
                raise RuntimeError("an online benchmark worker failed")
            span = [max(by[i][1][k] for i in range(4)) - min(by[i][0][k] for i in range(4))
                    for k in range(rounds)]
    per_wheel = [_median_us(x) for x in local]
    seq = [sum(local[i][k] for i in range(4)) for k in range(rounds)]
    out: dict[str, Any] = {
        "rounds": rounds,
        "center_us": _median_us(center),
        "local_us": max(per_wheel),
        "local_per_wheel_us": dict(zip(("FR", "FL", "RR", "RL"), per_wheel, strict=True)),
        "locals_sequential_us": _median_us(seq),
        "centralized_us": _median_us(central),
    }
    cen = out["centralized_us"]
    out["ratio_parallel"] = (out["center_us"] + out["local_us"]) / cen
    out["ratio_sequential"] = (out["center_us"] + out["locals_sequential_us"]) / cen
    if span:
        out["locals_parallel_measured_us"] = _median_us(span)
        out["ratio_parallel_measured"] = (out["center_us"] + out["locals_parallel_measured_us"]
                                          ) / cen
    else:
        out["locals_parallel_measured_us"] = out["ratio_parallel_measured"] = None
    scale = PAPER_ROUNDS * 1e-6
    out["totals_for_200_rounds_s"] = {
        "4wics_parallel": (out["center_us"] + out["local_us"]) * scale,
        "4wics_sequential": (out["center_us"] + out["locals_sequential_us"]) * scale,
        "centralized": cen * scale}
    out["paper"] = {"4wics_s": PAPER_4WICS_S, "traditional_s": PAPER_TRADITIONAL_S,
                    "rounds": PAPER_ROUNDS, "ratio": PAPER_4WICS_S / PAPER_TRADITIONAL_S,
                    "note": "MATLAB, Sect. 4.3"}
    out["targets"] = {
        "ratio_parallel_at_most_0.294": out["ratio_parallel"] <= 0.294,
        "ratio_sequential_at_most_0.5": out["ratio_sequential"] <= 0.5}
    out["environment"] = {"blas_threads": 1, "cpu_count": os.cpu_count(),
                          "load_average": list(os.getloadavg())
                          if hasattr(os, "getloadavg") else None}
    return out
