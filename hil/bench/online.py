"""Online-redesign benchmark (paper Sect. 4.3), like for like: one solver, counted flops,
CPython and MicroPython times.

In each round the sprung-mass estimate changes (a sweep of +/- 20 % around Table 1's
730 kg) and every layer redoes what its shipped controller needs for it
(:mod:`design.rounds`): the center its masses, force split and lateral reference; each
local its quarter car, sampled cost and noise and its Riccati solutions (rear LQG, front
H-infinity with the level re-searched from last round's); the centralized controller the
same on the full 24-state model. Both architectures run the same portable solver
(:mod:`firmware_py.riccati`, pure Python), so the times compare arithmetic, not library
call overheads.

Measured, per architecture (JSON key ``online``, ``architectures``): flops per round
(counted by the solver), CPython time per round (this process, each layer timed on its
own, medians) and MicroPython time per round (the WebAssembly port under Node, few
rounds: it is about 30x slower than CPython on this arithmetic). ``ratio_parallel`` =
(center + slowest local) / centralized, each layer timed on its own: one ECU per wheel,
as in the car; ``ratio_sequential`` = (center + four locals) / centralized. On CPython
the four locals are also run in four processes released together each round
(``locals_4proc_us``: first start to last end), which on a machine with fewer cores
than four waits for cores; ``environment.cpu_count`` says how many there were.
"""

from __future__ import annotations

import gc
import json
import multiprocessing as mp
import os
import platform
import shutil
import statistics
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fourwics_contract import WHEELS

PAPER_4WICS_S = 1.163
PAPER_TRADITIONAL_S = 3.954
PAPER_ROUNDS = 200
DEFAULT_ROUNDS = 20
DEFAULT_MPY_ROUNDS = 2
TIMEOUT_S = 600.0
SOLVER = "firmware_py.riccati: scaled structure-preserving doubling, pure Python"
# Runs the rounds of inputs.jsonl ({"m_c": kg} per line) in MicroPython: outputs.jsonl
# holds per round each layer's [us, flops] (and the matrices with "emit")
MAIN_PY = '''\
import gc
import json
import time

import riccati as R
import rounds


def main():
    with open("problems.json") as f:
        P = json.load(f)
    state = [{"gamma_index": j} for j in P["gamma_index"]] + [{}, {}]
    out = open("outputs.jsonl", "w")
    n = 0
    for line in open("inputs.jsonl"):
        line = line.strip()
        if not line:
            continue
        m_c = json.loads(line)["m_c"]
        row = {}
        gc.collect()  # each layer on its own: not the last one's garbage
        R.reset_flops()
        t0 = time.ticks_us()
        c = rounds.center_round(P["center"], m_c)
        row["center"] = [time.ticks_diff(time.ticks_us(), t0), R.flops()]
        loc = []
        for i in range(4):
            gc.collect()
            R.reset_flops()
            t0 = time.ticks_us()
            o = rounds.local_round(P["local"][i], m_c * P["center"]["mass_fractions"][i],
                                   state[i])
            loc.append([time.ticks_diff(time.ticks_us(), t0), R.flops(),
                        o.get("gamma_tests", 0)])
            if P["emit"]:
                row["local_%d" % i] = [o["A"], o["B"], o["C"], o["D"]]
        row["locals"] = loc
        gc.collect()
        R.reset_flops()
        t0 = time.ticks_us()
        o = rounds.centralized_round(P["centralized"], m_c)
        row["centralized"] = [time.ticks_diff(time.ticks_us(), t0), R.flops()]
        if P["emit"]:
            row["centralized_abcd"] = [o["A"], o["B"], o["C"], o["D"]]
            row["center_out"] = c
        out.write(json.dumps(row))
        out.write("\\n")
        n += 1
    out.close()
    with open("stats.json", "w") as f:
        json.dump({"steps": n, "step_us_total": 0, "step_us_max": 0}, f)


main()
'''


def problems(emit: bool = False) -> dict[str, Any]:
    """The rounds' mass-independent data for the paper vehicle and the shipped design
    settings, plus the front locals' starting level (the shipped calibration's)."""
    from design.calibrate import DesignSettings
    from design.online import center_problem, centralized_problem, gamma_index, local_problem
    from firmware_py.calibration import default_calibration_path
    from plant_sim.params import PAPER

    s = DesignSettings()
    cal = json.loads(default_calibration_path("4wics").read_text())
    return {"center": center_problem(PAPER, s, cal["center"]["preview"]),
            "local": [local_problem(PAPER, s, i) for i in range(4)],
            "centralized": centralized_problem(PAPER, s),
            "gamma_index": [gamma_index(cal["local"][w]["gamma"]) for w in ("FR", "FL")],
            "emit": emit}


def masses(rounds: int) -> list[float]:
    from design.online import mass_estimates
    from plant_sim.params import PAPER

    return mass_estimates(PAPER, rounds)


def time_rounds_cpython(probs: dict[str, Any], m_cs: Sequence[float]) -> list[dict[str, Any]]:
    """Each round, each layer timed on its own (ns) with its flop count (one process)."""
    from design import rounds
    from firmware_py import riccati as R  # noqa: N812 - as in design.rounds

    clock = time.perf_counter_ns
    state: list[dict[str, int]] = [{"gamma_index": j} for j in probs["gamma_index"]]
    state += [{}, {}]
    out = []
    for m_c in m_cs:
        row: dict[str, Any] = {}
        gc.collect()  # each layer on its own: not the last one's garbage
        R.reset_flops()
        t0 = clock()
        rounds.center_round(probs["center"], m_c)
        row["center"] = [clock() - t0, R.flops()]
        loc = []
        for i in range(4):
            gc.collect()
            R.reset_flops()
            t0 = clock()
            o = rounds.local_round(probs["local"][i],
                                   m_c * probs["center"]["mass_fractions"][i], state[i])
            loc.append([clock() - t0, R.flops(), o.get("gamma_tests", 0)])
        row["locals"] = loc
        gc.collect()
        R.reset_flops()
        t0 = clock()
        rounds.centralized_round(probs["centralized"], m_c)
        row["centralized"] = [clock() - t0, R.flops()]
        out.append(row)
    return out


def _local_worker(index: int, probs: dict[str, Any], m_cs: list[float], barrier: Any,
                  results: Any) -> None:
    """Child: one wheel's rounds, one per barrier release (timestamps in ns)."""
    from design import rounds

    state: dict[str, int] = ({"gamma_index": probs["gamma_index"][index]} if index < 2
                             else {})
    q = probs["local"][index]
    frac = probs["center"]["mass_fractions"][index]
    clock = time.perf_counter_ns
    starts, ends = [], []
    try:
        for m_c in m_cs:
            gc.collect()
            barrier.wait(TIMEOUT_S)
            t0 = clock()
            rounds.local_round(q, m_c * frac, state)
            ends.append(clock())
            starts.append(t0)
            barrier.wait(TIMEOUT_S)
    except threading.BrokenBarrierError:
        results.put((index, None, None))
        return
    results.put((index, starts, ends))


def time_locals_4proc(probs: dict[str, Any], m_cs: list[float]) -> list[int]:
    """Per round, first start to last end (ns) of the four locals in four processes."""
    ctx: Any = mp.get_context("spawn")
    barrier = ctx.Barrier(5)
    q = ctx.Queue()
    procs = [ctx.Process(target=_local_worker, args=(i, probs, m_cs, barrier, q), daemon=True)
             for i in range(4)]
    for p in procs:
        p.start()
    try:
        for _ in m_cs:
            barrier.wait(TIMEOUT_S)
            barrier.wait(TIMEOUT_S)
        got = [q.get(timeout=TIMEOUT_S) for _ in range(4)]
    finally:
        for p in procs:
            p.join(TIMEOUT_S)
            if p.is_alive():
                p.terminate()
    by = {i: (s, e) for i, s, e in got}
    if any(v[0] is None for v in by.values()):
        raise RuntimeError("an online benchmark worker failed")
    return [max(by[i][1][k] for i in range(4)) - min(by[i][0][k] for i in range(4))
            for k in range(len(m_cs))]


def micropython_package(out_dir: Path, probs: dict[str, Any]) -> Path:
    """A folder MicroPython runs: the portable solver, the rounds, the problems, main.py."""
    import design.rounds
    import firmware_py.riccati

    out_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(firmware_py.riccati.__file__, out_dir / "riccati.py")
    shutil.copyfile(design.rounds.__file__, out_dir / "rounds.py")
    (out_dir / "problems.json").write_text(json.dumps(probs))
    (out_dir / "main.py").write_text(MAIN_PY)
    return out_dir


def time_rounds_micropython(probs: dict[str, Any], m_cs: Sequence[float],
                            work: Path | None = None) -> tuple[list[dict[str, Any]], str]:
    """The rounds under MicroPython (us per layer, flops); and its version string.
    RuntimeError when Node/npm or the package are unavailable."""
    from hil.deploy.micropython import run_micropython

    with tempfile.TemporaryDirectory() as tmp:
        base = work or Path(tmp)
        pkg = micropython_package(base / "online_mpy", probs)
        rows, stats = run_micropython(pkg, [{"m_c": m} for m in m_cs], base / "run")
    return rows, str(stats.get("implementation", "micropython"))


def _numpy_child(m_cs: list[float], j0: int, results: Any) -> None:
    from design.calibrate import DesignSettings
    from design.online import numpy_rounds
    from plant_sim.params import PAPER

    results.put(numpy_rounds(PAPER, DesignSettings(), m_cs, j0, time.perf_counter_ns))


def time_rounds_numpy(m_cs: list[float], j0: int) -> list[dict[str, Any]]:
    """:func:`design.online.numpy_rounds` in a fresh process whose BLAS runs one thread
    (threads contend on a shared machine; one ECU core has one)."""
    from design.calibrate import single_thread_blas

    ctx: Any = mp.get_context("spawn")
    with single_thread_blas():
        q = ctx.Queue()
        proc = ctx.Process(target=_numpy_child, args=(m_cs, j0, q), daemon=True)
        proc.start()
        rows: list[dict[str, Any]] = q.get(timeout=TIMEOUT_S)
        proc.join(TIMEOUT_S)
    return rows


def _median(xs: Sequence[float]) -> float:
    return float(statistics.median(xs))


def summarize(rows: list[dict[str, Any]], unit_to_us: float) -> dict[str, Any]:
    """Medians per layer and per architecture from :func:`time_rounds_cpython` rows (or
    MicroPython's, in us: ``unit_to_us`` 1)."""
    center = [r["center"][0] * unit_to_us for r in rows]
    per = [[r["locals"][i][0] * unit_to_us for r in rows] for i in range(4)]
    central = [r["centralized"][0] * unit_to_us for r in rows]
    seq = [center[k] + sum(per[i][k] for i in range(4)) for k in range(len(rows))]
    local_med = [_median(x) for x in per]
    out: dict[str, Any] = {"center_us": _median(center),
           "local_us": dict(zip(WHEELS, local_med, strict=True)),
           "slowest_local_us": max(local_med),
           "sequential_us": _median(seq),
           "parallel_us": _median(center) + max(local_med),
           "centralized_us": _median(central)}
    out["ratio_sequential"] = out["sequential_us"] / out["centralized_us"]
    out["ratio_parallel"] = out["parallel_us"] / out["centralized_us"]
    return out


def flop_counts(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Flops per round (medians over the rounds) and H-infinity level tests."""
    center = _median([r["center"][1] for r in rows])
    per = [_median([r["locals"][i][1] for r in rows]) for i in range(4)]
    central = _median([r["centralized"][1] for r in rows])
    return {"center": center, "local": dict(zip(WHEELS, per, strict=True)),
            "sequential": center + sum(per), "parallel": center + max(per),
            "centralized": central, "ratio_sequential": (center + sum(per)) / central,
            "ratio_parallel": (center + max(per)) / central,
            "gamma_tests_per_round": {w: _median([r["locals"][i][2] for r in rows])
                                      for i, w in enumerate(WHEELS[:2])}}


def run_online_bench(rounds: int = DEFAULT_ROUNDS, parallel: bool = True,
                     micropython_rounds: int = DEFAULT_MPY_ROUNDS) -> dict[str, Any]:
    """The ``online`` section of the benchmark JSON (module docstring). MicroPython is
    skipped (``micropython: null`` with the reason) when ``micropython_rounds`` is 0 or
    Node/npm are unavailable."""
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    if micropython_rounds < 0:
        raise ValueError(f"micropython rounds must be >= 0, got {micropython_rounds}")
    load_before = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    probs = problems()
    m_cs = masses(rounds)
    rows = time_rounds_cpython(probs, m_cs)
    cpy = summarize(rows, 1e-3)
    fl = flop_counts(rows)
    npy = summarize(time_rounds_numpy(m_cs, probs["gamma_index"][0]), 1e-3)
    four: dict[str, Any] = {"locals_4proc_us": None, "ratio_parallel_4proc": None}
    if parallel:
        span_us = _median(time_locals_4proc(probs, m_cs)) / 1e3
        four = {"locals_4proc_us": span_us,
                "ratio_parallel_4proc": (cpy["center_us"] + span_us) / cpy["centralized_us"]}
    mpy: dict[str, Any] | None = None
    mpy_note = "skipped (--micropython-rounds 0)"
    if micropython_rounds > 0:
        m_mpy = m_cs[:micropython_rounds]  # the CPython rounds' first masses
        try:
            mrows, impl = time_rounds_micropython(probs, m_mpy)
            same = all(a["centralized"][1] == b["centralized"][1]
                       and [x[1] for x in a["locals"]] == [x[1] for x in b["locals"]]
                       for a, b in zip(mrows, rows, strict=False))
            mpy = {"rounds": len(mrows), "implementation": impl, **summarize(mrows, 1.0),
                   "flops_equal_cpython": same}
            mpy_note = "WebAssembly port under Node (hil.deploy.micropython)"
        except RuntimeError as exc:
            mpy_note = f"unavailable: {exc}"
    arch = {
        "4wics": {"solver": SOLVER, "flops": {"center": fl["center"], "local": fl["local"],
                                              "sequential": fl["sequential"],
                                              "parallel": fl["parallel"]},
                  "cpython_us": {k: cpy[k] for k in ("center_us", "local_us", "sequential_us",
                                                     "parallel_us")} | four,
                  "micropython_us": None if mpy is None else {
                      k: mpy[k] for k in ("center_us", "local_us", "sequential_us",
                                          "parallel_us")}},
        "centralized": {"solver": SOLVER, "flops": fl["centralized"],
                        "cpython_us": cpy["centralized_us"],
                        "micropython_us": None if mpy is None else mpy["centralized_us"]},
    }
    ratios = {"flops": {"sequential": fl["ratio_sequential"], "parallel": fl["ratio_parallel"]},
              "cpython": {"sequential": cpy["ratio_sequential"],
                          "parallel": cpy["ratio_parallel"],
                          "parallel_4proc": four["ratio_parallel_4proc"]},
              "micropython": None if mpy is None else {"sequential": mpy["ratio_sequential"],
                                                       "parallel": mpy["ratio_parallel"]},
              "numpy": {"sequential": npy["ratio_sequential"], "parallel": npy["ratio_parallel"]}}
    out: dict[str, Any] = {
        "rounds": rounds, "mass_range_kg": [min(m_cs), max(m_cs)],
        "what": "per round: center masses/split/lateral reference; locals: quarter car, ZOH, "
                "Van Loan cost and noise, LQG (rear) or H-infinity level search + central "
                "controller (front); centralized: the same LQG on the 24-state model; "
                "preview taps kept (see stale_taps in the README)",
        "architectures": arch, "ratios": ratios, "flops": fl, "cpython": cpy,
        "micropython": mpy, "micropython_note": mpy_note,
        "numpy": {"what": "the same rounds with the design's numpy/scipy/python-control code "
                          "(design.online.numpy_rounds), one BLAS thread", **npy},
        # the keys of earlier versions (CPython, medians per round)
        "center_us": cpy["center_us"], "local_us": cpy["slowest_local_us"],
        "locals_sequential_us": cpy["sequential_us"] - cpy["center_us"],
        "centralized_us": cpy["centralized_us"], "ratio_parallel": cpy["ratio_parallel"],
        "ratio_sequential": cpy["ratio_sequential"],
        "locals_parallel_measured_us": four["locals_4proc_us"],
        "ratio_parallel_measured": four["ratio_parallel_4proc"],
    }
    scale = PAPER_ROUNDS * 1e-6
    out["totals_for_200_rounds_s"] = {"4wics_parallel": cpy["parallel_us"] * scale,
                                      "4wics_sequential": cpy["sequential_us"] * scale,
                                      "centralized": cpy["centralized_us"] * scale}
    out["paper"] = {"4wics_s": PAPER_4WICS_S, "traditional_s": PAPER_TRADITIONAL_S,
                    "rounds": PAPER_ROUNDS, "ratio": PAPER_4WICS_S / PAPER_TRADITIONAL_S,
                    "note": "MATLAB, Sect. 4.3"}
    mr = ratios["micropython"]
    out["targets"] = {
        "micropython_sequential_at_most_0.5": None if mr is None else mr["sequential"] <= 0.5,
        "micropython_parallel_at_most_0.294": None if mr is None else mr["parallel"] <= 0.294}
    out["environment"] = {"python": platform.python_version(), "cpu_count": os.cpu_count(),
                          "load_average_before": load_before,
                          "load_average_after": list(os.getloadavg())
                          if hasattr(os, "getloadavg") else None}
    return out
