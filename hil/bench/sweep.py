"""Sweep benchmarks (not tests): the issue's 200-case grid, and scaling with workers.

``fourwics bench-sweep [--json OUT] [--skip-full] [--repeats 2]``

(a) 200 cases of 20 s simulated (ISO C and D, 40/60/80/100 km/h, seeds 0-4, payloads
0/75/150/225/300 kg, 4WICS only) with the local process pool of ``--workers`` (default
2) processes, through ``fourwics sweep`` itself into a fresh directory.

(b) Scaling on a smaller grid (16 cases of 20 s): pairs of runs with 1 then 2 workers
(the same pool engine, warmed up), ``--repeats`` pairs, fresh directories; the ratio
of the median wall times and the median of the per-pair ratios (a pair's two runs see
about the same load from other users), and the CPU-bound ratio (the busiest of the two
workers' CPU time over the 1-worker run's CPU time: the ratio with a free core each).
Each run also reports its CPU time (this process and its reaped pool workers, user +
system) and the 1-minute load average before it: on a machine shared with other
users the wall-time ratio only means something next to the CPU time actually
obtained (``cpu / wall`` is the parallelism the run got).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from hil.analysis.stats import median
from hil.sim.sweep import (
    SweepGrid,
    check_grid,
    parse_payloads,
    parse_roads,
    parse_seeds,
    parse_speeds,
    run_sweep,
)


def sweep_grid(roads: str, speeds: str, seeds: str = "0", payloads: str = "0",
               duration_s: float = 20.0) -> SweepGrid:
    """A 4WICS grid as ``fourwics sweep --roads ... --controllers 4wics`` takes it."""
    return SweepGrid(parse_roads(roads), parse_speeds(speeds), parse_payloads(payloads),
                     parse_seeds(seeds), ("4wics",), duration_s)


FULL_GRID = sweep_grid("iso-C,iso-D", "40,60,80,100", "0-4", "0,75,150,225,300")
SCALING_GRID = sweep_grid("iso-C", "40,60,80,100", "0-3")
WARM_UP_GRID = sweep_grid("iso-C", "60", duration_s=1.0)


def timed_sweep(grid: SweepGrid, workers: int) -> dict[str, Any]:
    """One sweep (``fourwics sweep``'s checks and run, no figures) into a fresh directory:
    wall and CPU time (s)."""
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="fourwics-bench-sweep-") as tmp:
        t0, c0 = time.perf_counter(), os.times()
        check_grid(grid)
        doc = run_sweep(grid, Path(tmp), workers, figures=False)
        t1, c1 = time.perf_counter(), os.times()
        per_worker: dict[str, float] = {}
        for f in (Path(tmp) / "cases").glob("*.json"):
            case = json.loads(f.read_text())
            w = case["sweep_worker"]
            per_worker[w] = per_worker.get(w, 0.0) + case["sweep_cpu_time_s"]
    if doc["failed"]:
        raise RuntimeError(f"sweep failed: {doc['failed'][0]}")
    # the pool's workers are forkserver children, not ours: their CPU time comes from
    # the cases themselves (``sweep_cpu_time_s``), this process's from os.times()
    parent_cpu = c1.user - c0.user + c1.system - c0.system
    cpu = doc["cases_cpu_time_s"] + parent_cpu
    wall = t1 - t0
    return {"workers": workers, "cases": len(doc["rows"]), "wall_s": wall,
            "cases_cpu_s": doc["cases_cpu_time_s"], "parent_cpu_s": parent_cpu,
            "cpu_s": cpu, "parallelism": cpu / wall, "load_avg_1min_before": load,
            "busiest_worker_cpu_s": max(per_worker.values()), "n_workers_used": len(per_worker)}


def run_benchmark(workers: int = 2, repeats: int = 5, skip_full: bool = False
                  ) -> dict[str, Any]:
    """(a) unless ``skip_full``, then (b) with ``repeats`` pairs; the numbers as a dict."""
    if workers < 1 or repeats < 1:
        raise ValueError("--workers and --repeats must be >= 1")
    result: dict[str, Any] = {"cores": len(os.sched_getaffinity(0))}
    if not skip_full:
        full = timed_sweep(FULL_GRID, workers)
        full["target_wall_s"] = 60.0
        full["pass"] = full["wall_s"] <= 60.0
        result["full_200"] = full
    timed_sweep(WARM_UP_GRID, 2)  # starts the forkserver (imports) outside the timings
    runs = []
    for _ in range(repeats):
        for w in (1, 2):
            runs.append(timed_sweep(SCALING_GRID, w))
    one = [r["wall_s"] for r in runs if r["workers"] == 1]
    two = [r["wall_s"] for r in runs if r["workers"] == 2]
    ratio = median(two) / median(one)
    pair = median([b / a for a, b in zip(one, two, strict=True)])
    result["scaling"] = {"runs": runs, "median_wall_1_s": median(one),
                         "median_wall_2_s": median(two), "ratio_2_over_1": ratio,
                         "median_pair_ratio_2_over_1": pair,
                         "median_parallelism_1": median(
                             [r["parallelism"] for r in runs if r["workers"] == 1]),
                         "median_parallelism_2": median(
                             [r["parallelism"] for r in runs if r["workers"] == 2]),
                         # what the ratio would be with a free core per worker: the
                         # busiest worker's CPU time against the whole serial CPU time
                         "cpu_bound_ratio_2_over_1": median(
                             [b["busiest_worker_cpu_s"] / a["cpu_s"] for a, b in zip(
                                 runs[0::2], runs[1::2], strict=True)]),
                         "target_ratio": 0.6, "pass": ratio <= 0.6}
    return result
