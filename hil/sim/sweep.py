"""Scenario sweeps: the offline run of ``fourwics sim`` over a grid of conditions.

A :class:`SweepGrid` is the product roads x speeds x payloads x seeds x controllers;
each :class:`SweepCase` is one ``fourwics sim`` run and :func:`run_case` computes
exactly the document ``fourwics sim --json`` writes (:func:`hil.reports.sim.sim_report`
over :func:`hil.sim.offline.run_offline`).

Resumable: :class:`CaseStore` keeps one JSON file per finished case under
``DIR/cases/``, named by the case's arguments and a SHA-256 key over the arguments, the
nominal vehicle fingerprint, the shipped calibrations and (for ``csv:`` roads) the
profile file. Files are written to a temporary name and renamed, so a case file is
either complete or absent; the parent process writes each case as soon as it arrives,
so an interrupted sweep loses only the cases in flight.

Engines: a local process pool (:func:`run_local`) or a Dask distributed cluster
(:func:`run_dask`, optional extra ``fourwics[cluster]``). Workers only compute; they
need the same fourwics installed, not a shared file system.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import os
import re
import signal
import socket
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol

from firmware_py.calibration import CALIBRATION_DIR
from hil.reports.sim import sim_report
from hil.reports.sweep import sweep_markdown, write_csv, write_heatmaps, write_parquet
from hil.sim import offline
from hil.sim.offline import SimConfig, run_offline
from plant_sim.params import PAPER, VehicleParams, fingerprint
from plant_sim.roads import read_profile_csv

CASE_FORMAT = "fourwics-sweep-case-1"  # bump when a code change invalidates stored cases
ROAD_HELP = "bump, c-road, iso-A..iso-H, csv:PATH"
_ISO_RE = re.compile(r"^iso-([A-Ha-h])$")
_SEED_RANGE_RE = re.compile(r"^(\d+)\s*-\s*(\d+)$")
_SCHEDULER_RE = re.compile(r"^(tcp|tls)://[^\s:/]+:\d{1,5}$")


# --- grid ------------------------------------------------------------------------------
def _items(text: str, option: str) -> list[str]:
    items = [s.strip() for s in text.split(",")]
    if all(not s for s in items):
        raise ValueError(f"empty grid: {option} gives no values")
    if any(not s for s in items):
        raise ValueError(f"{option} has an empty item in {text!r}")
    return items


def _no_duplicates(values: Sequence[Any], shown: Sequence[str], option: str) -> None:
    seen: dict[Any, str] = {}
    for v, s in zip(values, shown, strict=True):
        if v in seen:
            raise ValueError(f"duplicate key in {option}: {s!r} repeats {seen[v]!r}")
        seen[v] = s


def normalize_road(road: str) -> str:
    """The canonical name of a road (``iso-c``, ``c-road`` -> ``iso-C``); ValueError if unknown.

    Two names with one canonical form give the same road, so a grid may not hold both.
    """
    if road.lower() == "bump":
        return "bump"
    if road.lower() == "c-road":
        return "iso-C"
    if m := _ISO_RE.match(road):
        return f"iso-{m.group(1).upper()}"
    if road.lower().startswith("csv:"):
        path = road[4:].strip()
        if not path:
            raise ValueError("road 'csv:PATH' needs a file path after 'csv:'")
        read_profile_csv(path)  # raises ValueError on a missing or malformed file
        return f"csv:{Path(path).resolve()}"
    raise ValueError(f"unknown road {road!r}; choose from {ROAD_HELP}")


def parse_roads(text: str) -> tuple[str, ...]:
    """``--roads``: comma-separated road names, kept as given (validated, no duplicates)."""
    roads = _items(text, "--roads")
    _no_duplicates([normalize_road(r) for r in roads], roads, "--roads")
    return tuple(roads)


def _floats(text: str, option: str, unit: str, minimum_exclusive: bool) -> tuple[float, ...]:
    items = _items(text, option)
    values: list[float] = []
    for s in items:
        try:
            v = float(s)
        except ValueError:
            raise ValueError(f"{option}: {s!r} is not a number ({unit})") from None
        ok = math.isfinite(v) and (v > 0.0 if minimum_exclusive else v >= 0.0)
        if not ok:
            bound = "> 0" if minimum_exclusive else ">= 0"
            raise ValueError(f"{option}: {s!r} must be a finite number {bound} {unit}")
        values.append(v)
    _no_duplicates(values, items, option)
    return tuple(values)


def parse_speeds(text: str) -> tuple[float, ...]:
    """``--speeds``: vehicle speeds in km/h (> 0)."""
    return _floats(text, "--speeds", "km/h", minimum_exclusive=True)


def parse_payloads(text: str) -> tuple[float, ...]:
    """``--payload-kg``: masses (kg, >= 0) added to the simulated body at the seat."""
    return _floats(text, "--payload-kg", "kg", minimum_exclusive=False)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds``: integers >= 0 and inclusive ranges, e.g. ``0-9`` or ``0-4,10,20-21``."""
    seeds: list[int] = []
    shown: list[str] = []
    for s in _items(text, "--seeds"):
        if m := _SEED_RANGE_RE.match(s):
            lo, hi = int(m.group(1)), int(m.group(2))
            if hi < lo:
                raise ValueError(f"--seeds: range {s!r} is empty (end before start)")
            seeds.extend(range(lo, hi + 1))
            shown.extend(str(v) for v in range(lo, hi + 1))
        elif s.isdigit():
            seeds.append(int(s))
            shown.append(s)
        else:
            raise ValueError(f"--seeds: {s!r} is not a seed >= 0 or a range like 0-9")
    _no_duplicates(seeds, shown, "--seeds")
    return tuple(seeds)


def parse_controllers(text: str) -> tuple[str, ...]:
    """``--controllers``: names from :data:`hil.sim.offline.CONTROLLERS`."""
    names = [s.lower() for s in _items(text, "--controllers")]
    known = offline.CONTROLLERS  # read at call time: other modules may add controllers
    for n in names:
        if n not in known:
            raise ValueError(f"unknown controller {n!r}; choose from {', '.join(known)}")
    _no_duplicates(names, names, "--controllers")
    return tuple(names)


@dataclass(frozen=True)
class SweepCase:
    """One run: the arguments of ``fourwics sim`` for one grid point."""

    road: str  # as given on the command line
    speed_kmh: float
    payload_kg: float
    seed: int
    controller: str
    duration_s: float | None = None  # None: the road's ``fourwics sim`` default
    params: VehicleParams = PAPER  # nominal vehicle (the calibrations' fingerprint)
    sensor_noise: bool = True  # the sensors' noise (False: ideal sensors)

    def sim_config(self) -> SimConfig:
        return SimConfig(scenario=self.road, controller=self.controller,
                         speed_kmh=self.speed_kmh, duration_s=self.duration_s, seed=self.seed,
                         params=self.params, payload_kg=self.payload_kg,
                         sensor_noise=self.sensor_noise)

    def args(self) -> dict[str, Any]:
        """The case's arguments as JSON data (resolved duration)."""
        return {"road": self.road, "speed_kmh": self.speed_kmh, "payload_kg": self.payload_kg,
                "seed": self.seed, "controller": self.controller,
                "duration_s": self.sim_config().resolved_duration_s,
                "sensor_noise": self.sensor_noise}

    def condition(self) -> tuple[str, float, float]:
        """(road, speed, payload): the cases that differ only in seed and controller."""
        return (self.road, self.speed_kmh, self.payload_kg)


@dataclass(frozen=True)
class SweepGrid:
    """The product of the five axes, in this order (seed and controller innermost)."""

    roads: tuple[str, ...]
    speeds_kmh: tuple[float, ...]
    payloads_kg: tuple[float, ...]
    seeds: tuple[int, ...]
    controllers: tuple[str, ...]
    duration_s: float | None = None
    params: VehicleParams = PAPER
    sensor_noise: bool = True

    def __post_init__(self) -> None:
        for name in ("roads", "speeds_kmh", "payloads_kg", "seeds", "controllers"):
            if not getattr(self, name):
                raise ValueError(f"empty grid: no {name.split('_')[0]}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s)
                                                and self.duration_s > 0.0):
            raise ValueError(f"--duration must be a finite number > 0 s, got {self.duration_s}")

    def cases(self) -> list[SweepCase]:
        return [SweepCase(r, v, p, s, c, self.duration_s, self.params, self.sensor_noise)
                for r in self.roads for v in self.speeds_kmh for p in self.payloads_kg
                for s in self.seeds for c in self.controllers]

    def to_dict(self) -> dict[str, Any]:
        return {"roads": list(self.roads), "speeds_kmh": list(self.speeds_kmh),
                "payloads_kg": list(self.payloads_kg), "seeds": list(self.seeds),
                "controllers": list(self.controllers), "duration_s": self.duration_s,
                "sensor_noise": self.sensor_noise, "vehicle_name": self.params.name,
                "vehicle_fingerprint": fingerprint(self.params)}


# --- keys ------------------------------------------------------------------------------
@lru_cache(maxsize=64)
def _file_sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@lru_cache(maxsize=1)
def calibrations_sha256() -> str:
    """One hash over the shipped calibration files (any change invalidates active cases)."""
    h = hashlib.sha256()
    for p in sorted(Path(CALIBRATION_DIR).glob("*.json")):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def case_key(case: SweepCase) -> str:
    """SHA-256 over the case's arguments and everything else its result depends on."""
    cfg = case.sim_config()
    road_file = None
    if case.road.lower().startswith("csv:"):
        road_file = _file_sha256(str(Path(case.road[4:].strip()).resolve()))
    data = {
        "format": CASE_FORMAT,
        "args": case.args(),
        "plant_dt_s": cfg.plant_dt_s,
        "apply_delay_s": cfg.apply_delay_s,
        "vehicle_fingerprint": fingerprint(case.params),
        "calibrations_sha256": None if case.controller == "passive" else calibrations_sha256(),
        "road_file_sha256": road_file,
    }
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "-", text).strip("-")[-40:]


def case_file_name(case: SweepCase, key: str) -> str:
    """Readable and unique: the arguments, then the first 16 hex digits of the key."""
    return (f"{_slug(case.road)}_v{case.speed_kmh:g}_p{case.payload_kg:g}_s{case.seed}_"
            f"{_slug(case.controller)}_{key[:16]}.json")


# --- store -----------------------------------------------------------------------------
class CaseStore:
    """Finished cases as JSON files under ``root/cases`` (atomic: temporary file + rename)."""

    def __init__(self, root: Path) -> None:
        self.dir = Path(root) / "cases"

    def prepare(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)

    def path(self, case: SweepCase, key: str) -> Path:
        return self.dir / case_file_name(case, key)

    def load(self, case: SweepCase, key: str) -> dict[str, Any] | None:
        """The stored document, or None when absent or not this case's (then it reruns)."""
        try:
            doc = json.loads(self.path(case, key).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(doc, dict) or doc.get("sweep_key") != key:
            return None
        return doc

    def save(self, case: SweepCase, key: str, report: dict[str, Any]) -> Path:
        doc = {"sweep_key": key, "sweep_case": case.args(), **report}
        final = self.path(case, key)
        tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
        with open(tmp, "w") as f:
            f.write(json.dumps(doc, indent=1, allow_nan=False) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
        return final


# --- engines ---------------------------------------------------------------------------
def run_case(case: SweepCase) -> dict[str, Any]:
    """The ``fourwics sim`` JSON document of one case (what ``sim --json`` writes).

    Adds ``sweep_cpu_time_s``, the CPU time (s) the worker spent on the case (a sweep
    can tell its computing from waiting for a busy machine), and ``sweep_worker``
    (``host:pid``).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # as ``fourwics sim`` does
        res = run_offline(case.sim_config())
    doc = sim_report(res, time.perf_counter() - t0)
    doc["sweep_cpu_time_s"] = time.process_time() - c0
    doc["sweep_worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return doc


Done = Callable[[SweepCase, dict[str, Any]], None]
Failed = Callable[[SweepCase, BaseException], None]


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


# One case is one core's work: BLAS threads inside a worker only compete with the other
# workers (and cost a factor ~3 in wall time on a busy machine, same numbers).
SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
                     "MKL_NUM_THREADS": "1"}


def _worker_init() -> None:
    # Ctrl-C goes to the whole process group: the parent decides, the running cases finish
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_local(cases: Sequence[SweepCase], workers: int, on_done: Done, on_failed: Failed) -> None:
    """Run ``cases`` on a pool of ``workers`` local processes (single-threaded BLAS).

    On KeyboardInterrupt the cases not started are cancelled, the running ones finish
    and are reported, then the interrupt propagates.
    """
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if not cases:
        return
    # forkserver: workers fork from a clean server that imported this module once
    # (fast start, and no fork of this process's threads, e.g. the progress bar's);
    # the server inherits the environment at its start
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["hil.sim.sweep", "hil.analysis.ride"])  # what run_case imports
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update({k: os.environ.get(k) or v for k, v in SINGLE_THREAD_ENV.items()})
    pool = ProcessPoolExecutor(max_workers=min(workers, len(cases)), mp_context=ctx,
                               initializer=_worker_init)
    futures: dict[Future[dict[str, Any]], SweepCase] = {}
    reported: set[Future[dict[str, Any]]] = set()
    try:
        futures = {pool.submit(run_case, c): c for c in cases}
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    try:
        _collect(futures, as_completed(futures), on_done, on_failed, reported)
    except KeyboardInterrupt:
        for f in futures:
            f.cancel()
        pool.shutdown(wait=True)
        finished = [f for f in futures if f.done() and not f.cancelled() and f not in reported]
        _collect(futures, finished, on_done, on_failed, reported)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _collect(futures: dict[Any, SweepCase], completed: Iterable[Any], on_done: Done,
             on_failed: Failed, reported: set[Any] | None = None) -> None:
    for fut in completed:
        if reported is not None:
            reported.add(fut)
        case = futures[fut]
        try:
            doc = fut.result()
        except Exception as exc:
            on_failed(case, exc)
        else:
            on_done(case, doc)


def check_scheduler_address(address: str) -> None:
    if not _SCHEDULER_RE.match(address):
        raise ValueError(f"--scheduler must look like tcp://HOST:PORT, got {address!r}")


def connect_scheduler(address: str, timeout_s: float = 10.0) -> Any:
    """A ``distributed.Client`` on ``address`` with at least one worker, else ValueError."""
    check_scheduler_address(address)
    try:
        from distributed import Client
    except ImportError:
        raise ValueError("--scheduler needs Dask: pip install 'fourwics[cluster]'") from None
    try:
        client = Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"cannot reach the Dask scheduler at {address}: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                         ) from None
    try:
        client.wait_for_workers(1, timeout=timeout_s)
    except (OSError, TimeoutError):
        client.close()
        raise ValueError(f"the Dask scheduler at {address} has no workers "
                         f"(waited {timeout_s:g} s)") from None
    return client


def run_dask(cases: Sequence[SweepCase], client: Any, on_done: Done, on_failed: Failed) -> None:
    """Run ``cases`` on the cluster behind ``client`` (from :func:`connect_scheduler`)."""
    from distributed import as_completed as dask_completed

    if not cases:
        return
    keys = [f"fourwics-case-{case_key(c)}" for c in cases]
    futs = client.map(run_case, list(cases), key=keys, pure=False)
    futures = dict(zip(futs, cases, strict=True))
    try:
        _collect(futures, dask_completed(futs), on_done, on_failed)
    finally:
        client.cancel(futs)


# --- rows ------------------------------------------------------------------------------
ROW_KEYS = ("road", "speed_kmh", "payload_kg", "seed", "controller", "rms",
            "weighted_rms_driver", "max_travel_m", "dynamic_tire_load_ratio",
            "lift_off_steps")


def case_row(case: SweepCase, doc: dict[str, Any]) -> dict[str, Any]:
    """One ``sweep.json`` row: the case's arguments and its ride metrics from ``sim``."""
    m = doc["metrics"]
    return {
        "road": case.road, "speed_kmh": case.speed_kmh, "payload_kg": case.payload_kg,
        "seed": case.seed, "controller": case.controller, "rms": m["rms"],
        "weighted_rms_driver": m["weighted_rms_driver"], "max_travel_m": m["max_travel_m"],
        "dynamic_tire_load_ratio": m["dynamic_tire_load_ratio"],
        "lift_off_steps": m["lift_off_steps"],
        "bump_stop_steps": m["bump_stop_steps"],
        "duration_s": doc["config"]["duration_s"],
        "calibration_version": doc.get("calibration_version"),
    }


# --- a whole sweep -----------------------------------------------------------------------
class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep: the running cases finished and are stored."""

    def __init__(self, stored: int, total: int, store: Path) -> None:
        super().__init__(f"{stored} of {total} cases are stored in {store}")
        self.stored, self.total, self.store = stored, total, store


def check_grid(grid: SweepGrid) -> None:
    """One control period per controller: a calibration for another vehicle, or
    parameters the model cannot run, fail here instead of in every case (ValueError)."""
    for case in grid.cases()[: len(grid.controllers)]:
        run_offline(replace(case, duration_s=0.02).sim_config())


class Progress(Protocol):
    def update(self) -> object: ...

    def close(self) -> object: ...


def run_sweep(grid: SweepGrid, out: Path, workers: int, client: Any = None, *,
              scheduler: str = "", figures: bool = True,
              progress: Callable[[int, int], Progress] | None = None) -> dict[str, Any]:
    """Run the cases of ``grid`` not yet stored in ``out/cases/`` (on ``client``, a Dask
    client connected to ``scheduler``, else a pool of ``workers``), then write
    ``sweep.json``, ``sweep.csv`` (and ``sweep.parquet`` when pyarrow is installed),
    ``sweep.md`` and (``figures``) the heatmaps; the document of ``sweep.json`` with
    ``figures`` (the PNG paths) and ``parquet`` (whether it was written). ``progress(total,
    done)``: a progress bar, updated per case. OSError when ``out`` cannot be written;
    :class:`SweepInterrupted` on Ctrl-C.
    """
    cases = grid.cases()
    keys = {c: case_key(c) for c in cases}
    store = CaseStore(out)
    store.prepare()
    docs: dict[SweepCase, dict[str, Any]] = {}
    for c in cases:
        doc = store.load(c, keys[c])
        if doc is not None:
            docs[c] = doc
    todo = [c for c in cases if c not in docs]
    failed: list[tuple[SweepCase, str]] = []
    bar = progress(len(cases), len(docs)) if progress is not None else None

    def done(case: SweepCase, doc: dict[str, Any]) -> None:
        store.save(case, keys[case], doc)
        docs[case] = doc
        if bar is not None:
            bar.update()

    def fail(case: SweepCase, exc: BaseException) -> None:
        failed.append((case, f"{type(exc).__name__}: {exc}"))
        if bar is not None:
            bar.update()

    t0 = time.perf_counter()
    try:
        if client is not None:
            run_dask(todo, client, done, fail)
        else:
            run_local(todo, workers, done, fail)
    except KeyboardInterrupt:
        raise SweepInterrupted(len(docs), len(cases), store.dir) from None
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    rows = [case_row(c, docs[c]) for c in cases if c in docs]
    cpu = sum(float(docs[c].get("sweep_cpu_time_s", 0.0)) for c in todo if c in docs)
    stats = {"cases_total": len(cases), "cases_run": len(todo) - len(failed),
             "cases_skipped": len(cases) - len(todo), "cases_failed": len(failed),
             "wall_time_s": wall, "cases_cpu_time_s": cpu,
             "engine": f"dask {scheduler}" if client is not None
             else f"local pool, {workers} worker(s)"}
    grid_dict = grid.to_dict()
    doc_out = {"format": "fourwics-sweep", "grid": grid_dict, **stats, "rows": rows,
               "failed": [{"case": c.args(), "error": e} for c, e in failed]}
    (out / "sweep.json").write_text(json.dumps(doc_out, indent=1, allow_nan=False) + "\n")
    write_csv(out / "sweep.csv", rows)
    parquet = write_parquet(out / "sweep.parquet", rows)
    pngs = write_heatmaps(rows, grid_dict, out) if figures else []
    (out / "sweep.md").write_text(sweep_markdown(rows, grid_dict, stats, pngs))
    return {**doc_out, "figures": pngs, "parquet": parquet}
