"""The report of one HIL run, from ``OUT/run.mcap`` (plus ``plant_result.json`` and
``processes.json`` when present): ``report.json``, ``report.md`` and PNG plots.

``report.json`` keys: ``messages``, ``chains``, ``bus_load``, ``nodes`` (from
:func:`hil.analysis.timing.analyze_file`), ``log``, ``ride`` (50 Hz metrics of the body
signals decoded from BodyImu1/BodyImu2), ``offline`` (the offline runner on the same
scenario/controller/seed/duration, sampled at the same 50 Hz instants, and the relative
differences in %), ``processes``, ``lockstep``, ``plant``, ``targets``, ``config``.

The 50 Hz body samples: cycle ``k`` of the log (counted from the first BodyImu frame by
AliveCounter steps) is the value the plant sent at ``t_k = k * 20 ms``; the offline
runner gives the same instant as the measurement its controller sees at cycle ``k``
(:func:`hil.sim.offline.run_offline`'s ``on_cycle`` hook). The ISO 2631 Wk weighting needs
the plant rate (>= 200 Hz), so ``weighted_rms_driver`` comes from the plant's own
plant-rate metrics in ``plant_result.json`` when present.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.calibration import DEFAULT_APPLY_DELAY_S, Calibration
from firmware_py.comm import codec
from firmware_py.comm.let import LetTable, let_table
from firmware_py.ecu.table import calibration_kind
from hil.analysis.counters import counter_steps
from hil.analysis.coverage import (
    MIN_CYCLE_FRACTION,
    OBSERVER_TOLERANCE_NS,
    coverage,
    expected_messages,
    observe_misses,
)
from hil.analysis.let import (
    OfflineTwin,
    arrival_offsets_ns,
    arrivals_by_cycle,
    collect_misses,
    compare_frames,
    frames_by_cycle,
    miss_keys,
    smallest_apply_delay_ns,
)
from hil.analysis.ride import (
    BODY_SIGNAL_SOURCES,
    BODY_SIGNALS,
    TABLE2_SIGNALS,
    band_rms,
    peak,
    rms,
)
from hil.analysis.slots import slot_report
from hil.analysis.stats import percentile
from hil.analysis.timing import (
    TimingConfig,
    TimingResult,
    analyze_arrays,
    crc_ok,
    extract_raw,
)
from hil.can.bus import bus_bitrate
from hil.can.schedule import Slot, schedule_table
from hil.harness.run_folder import (
    PROCESSES_NAME,
    RUN_CONFIG_NAME,
    TIMER_FLOOR_NAME,
    TRANSPORT_FLOOR_NAME,
    node_dir,
)
from hil.mcap_log import FrameArrays, read_frame_arrays, read_metadata
from hil.rig.calibration import controller_calibration, delay_warning
from hil.runtime.config import DBC_NODES, DEVELOPMENT_WARNING, RunConfig
from plant_sim.params import load_params

# the body IMU frames' DBC cycle time (20 ms: 50 Hz)
CONTROL_PERIOD_S = codec.get_database().spec("BodyImu1").cycle_time_ns / 1e9
BODY_FS_HZ = 1.0 / CONTROL_PERIOD_S
RIDE_GATED_SIGNALS = TABLE2_SIGNALS  # driver, heave, pitch, roll: the paper's Table 2
# a run with misses in more of its cycles than this is mostly fallback: its equality with
# offline re-simulated with those misses is inconclusive, not a pass
MAX_MISSED_CYCLE_FRACTION = 0.01


@dataclass(frozen=True)
class TargetLimits:
    """The issue's targets (ms, %, counts)."""

    center_jitter_p99_ms: float = 0.2  # without both floors; else the ratio below
    # center jitter p99 <= this x (timer floor p99 + transport floor p99 - p50): a period
    # seen in the log holds one wake-up and two hops
    center_jitter_floor_ratio: float = 2.0
    center_jitter_max_ms: float = 2.0
    sensor_to_command_p99_ms: float = 1.0  # without a transport floor; else the ratio
    sensor_to_command_floor_ratio: float = 3.0  # x the transport floor's one-hop p99
    command_to_applied_p99_ms: float = 1.0
    controller_cpu_percent: float = 10.0
    ride_difference_percent: float = 5.0


@dataclass
class BodySeries:
    """50 Hz body signals of a run: ``values[name][k]`` for cycles ``k = 0..n-1``."""

    values: dict[str, np.ndarray]
    cycles: int
    filled: dict[str, int]  # samples missing in the log, held from the previous one
    repeats: dict[str, int]


# -- body signals from the log -------------------------------------------------------


def _cycle_index(counters: np.ndarray, times_ns: np.ndarray, period_ns: int | None) -> np.ndarray:
    """Cycle number of each frame from its AliveCounter steps (wraps unwrapped by time)."""
    delta = counter_steps(counters, np.diff(times_ns), period_ns)
    return np.concatenate(([0], np.cumsum(delta))).astype(np.int64)


def body_series(fa: FrameArrays, *, realtime: bool = True) -> BodySeries:
    """Decode BodyImu1/BodyImu2 of a log into 50 Hz series (see module doc).

    ``realtime``: unwrap lost counter turns by log time (in lockstep the wall time
    between cycles says nothing about the cycle count).
    """
    db = codec.get_database()
    per_message: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    filled: dict[str, int] = {}
    repeats: dict[str, int] = {}
    for message in ("BodyImu1", "BodyImu2"):
        spec = db.spec(message)
        rows = np.flatnonzero((fa.arbitration_id == spec.frame_id) & ~fa.is_extended
                              & (fa.length == spec.dlc) & ~fa.is_error_frame)
        if rows.size:
            rows = rows[crc_ok(spec, fa.data[rows])]
        rows = rows[np.argsort(fa.log_time_ns[rows], kind="stable")]
        data = fa.data[rows]
        counters = extract_raw(data, spec.message.get_signal_by_name(codec.COUNTER_SIGNAL))
        if rows.size == 0:
            per_message[message] = (np.zeros(0, dtype=np.int64), data)
            continue
        k = _cycle_index(counters, fa.log_time_ns[rows],
                         spec.cycle_time_ns if realtime else None)
        keep = np.concatenate(([True], np.diff(k) > 0))  # drop repeated counters
        repeats[message] = int(np.count_nonzero(~keep))
        per_message[message] = (k[keep], data[keep])
    n = max((int(k[-1]) + 1 for k, _ in per_message.values() if k.size), default=0)
    values: dict[str, np.ndarray] = {}
    for name, (message, sig_name) in BODY_SIGNAL_SOURCES.items():
        k, data = per_message[message]
        if n == 0 or k.size == 0:
            continue
        sig = db.spec(message).message.get_signal_by_name(sig_name)
        phys = extract_raw(data, sig) * float(sig.scale) + float(sig.offset)
        out = np.full(n, np.nan)
        out[k] = phys
        # hold the last value over lost frames (counted in ``filled``)
        missing = np.isnan(out)
        filled[name] = int(np.count_nonzero(missing))
        if missing.any():
            idx = np.where(~missing, np.arange(n), 0)
            np.maximum.accumulate(idx, out=idx)
            out = out[idx]
            out[np.isnan(out)] = 0.0
        values[name] = out
    return BodySeries(values, n, filled, repeats)


def metrics_50hz(values: Mapping[str, np.ndarray], fs_hz: float = BODY_FS_HZ) -> dict[str, Any]:
    """rms, peak (all body signals) and band_rms 1-10 Hz (Table 2 signals) at ``fs_hz``."""
    sigs = {k: np.asarray(values[k], dtype=np.float64) for k in BODY_SIGNALS if k in values
            and len(values[k]) > 1}
    return {
        "fs_hz": fs_hz,
        "samples": int(min((v.size for v in sigs.values()), default=0)),
        "rms": {k: rms(v) for k, v in sigs.items()},
        "peak": {k: peak(v) for k, v in sigs.items()},
        "band_rms": {k: band_rms(sigs[k], fs_hz) for k in TABLE2_SIGNALS if k in sigs},
    }


def _pct(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b == 0.0 or not (math.isfinite(a) and math.isfinite(b)):
        return None
    return (a - b) / b * 100.0


def compare_metrics(hil: Mapping[str, Any], off: Mapping[str, Any]) -> dict[str, Any]:
    """Relative differences (HIL - offline) / offline in % of the 50 Hz metrics."""
    out: dict[str, Any] = {
        "rms": {k: _pct(v, off["rms"].get(k)) for k, v in hil["rms"].items()},
        "peak": {k: _pct(v, off["peak"].get(k)) for k, v in hil["peak"].items()},
        "band_rms": {
            sig: {b: _pct(v, off["band_rms"].get(sig, {}).get(b)) for b, v in bands.items()}
            for sig, bands in hil["band_rms"].items()
        },
    }
    return out


# -- offline reference ---------------------------------------------------------------
# (cfg, LET misses to re-simulate) -> the offline twin of the run (50 Hz body samples,
# plant-rate metrics, command and target frames by cycle): hil.sim.offline.offline_reference
# (cfg, misses, the run's trip counters): hil.sim.offline.offline_reference
OfflineReference = Callable[..., OfflineTwin]


def ride_comparison(hil: BodySeries, offline_values: Mapping[str, np.ndarray],
                    offline_plant_rate: Mapping[str, Any] | None,
                    plant_result: Mapping[str, Any] | None) -> tuple[dict[str, Any],
                                                                     dict[str, Any]]:
    """(``ride``, ``offline``) report sections over the samples both runs have."""
    n = min([hil.cycles, *(v.size for v in offline_values.values())])
    hil_cut = {k: v[:n] for k, v in hil.values.items()}
    off_cut = {k: np.asarray(v)[:n] for k, v in offline_values.items() if k in hil_cut}
    ride = metrics_50hz(hil.values)
    ride.update(cycles=hil.cycles, lost_samples_filled=hil.filled, repeated_frames=hil.repeats)
    w_hil = _plant_weighted_rms(plant_result)
    ride["weighted_rms_driver"] = w_hil
    ride["weighted_rms_note"] = (
        "ISO 2631-1 Wk weighting needs >= 200 Hz: value from the plant's plant-rate series "
        "(plant_result.json)" if w_hil is not None else
        "ISO 2631-1 Wk weighting needs >= 200 Hz; no plant_result.json with plant-rate "
        "metrics, so not available from the 50 Hz log"
    )
    offline: dict[str, Any] = {"samples_compared": n}
    if n > 1:
        hil_m = metrics_50hz(hil_cut)
        off_m = metrics_50hz(off_cut)
        diff = compare_metrics(hil_m, off_m)
        w_off = None if offline_plant_rate is None else offline_plant_rate.get(
            "weighted_rms_driver")
        diff["weighted_rms_driver"] = _pct(w_hil, w_off)
        sample_diff = {k: float(np.max(np.abs(hil_cut[k] - off_cut[k]))) for k in off_cut}
        offline.update(
            metrics=off_m,
            hil_metrics_same_samples=hil_m,
            weighted_rms_driver=w_off,
            difference_percent=diff,
            max_abs_sample_difference=sample_diff,
            gated_signals=list(RIDE_GATED_SIGNALS),
            max_abs_rms_difference_percent=_max_abs(
                [diff["rms"].get(s) for s in RIDE_GATED_SIGNALS] + [diff["weighted_rms_driver"]]
            ),
            max_abs_band_difference_percent=_max_abs(
                [v for bands in diff["band_rms"].values() for v in bands.values()]
            ),
        )
        if offline_plant_rate is not None:
            offline["plant_rate_metrics"] = {
                k: offline_plant_rate[k] for k in ("rms", "weighted_rms_driver",
                                                   "bump_stop_steps", "lift_off_steps")
                if k in offline_plant_rate
            }
    return ride, offline


def _max_abs(values: list[float | None]) -> float | None:
    vals = [abs(v) for v in values if v is not None]
    return max(vals) if vals else None


def _plant_weighted_rms(plant_result: Mapping[str, Any] | None) -> float | None:
    if not plant_result:
        return None
    for key in ("metrics", "ride_metrics", "plant_rate_metrics", "ride"):
        m = plant_result.get(key)
        if isinstance(m, Mapping) and m.get("weighted_rms_driver") is not None:
            return float(m["weighted_rms_driver"])
    value = plant_result.get("weighted_rms_driver")
    return None if value is None else float(value)


# -- targets -------------------------------------------------------------------------


def _target(passed: bool | None, value: Any, limit: str, note: str = "",
            applies: bool = True) -> dict[str, Any]:
    """One target: ``pass`` None only when the configuration says it does not apply
    (``applies`` False, ``note`` says why); a target that applies with nothing measured
    fails, its note saying what is missing."""
    if not applies:
        passed = None
    elif passed is None:
        passed, note = False, f"no data: {note or 'nothing measured'}"
    out: dict[str, Any] = {"pass": passed, "value": value, "limit": limit}
    if note:
        out["note"] = note
    return out


def _chain_p99_ms(chains: Mapping[str, Any], name: str) -> float | None:
    vals = [w["p99_us"] for w in chains.get(name, {}).values() if w.get("p99_us") is not None]
    return max(vals) / 1e3 if vals else None


def evaluate_targets(report: Mapping[str, Any], cfg: RunConfig,
                     limits: TargetLimits | None = None) -> dict[str, Any]:
    """Pass/fail of the issue's targets with the measured values (None: not applicable)."""
    lim = limits or TargetLimits()
    realtime = cfg.clock == "realtime"
    rt_note = "" if realtime else "wall-clock timing target: not applicable in lockstep"
    msgs = report.get("messages", {})
    out: dict[str, Any] = {}
    # center target jitter: the controller's top-level periodic output
    top = {"4wics": "CenterTargetsZ", "centralized": "CentralCmd_FR",
           "centralized-preview": "CentralCmd_FR"}.get(calibration_kind(cfg.controller) or "")
    jit = msgs.get(top, {}).get("jitter_ms", {}) if top else {}
    p99, mx = jit.get("p99"), jit.get("max")
    na = not realtime or top is None
    note = rt_note or ("" if top else "no controller messages (passive)")
    hop = (report.get("transport_floor") or {}).get("one_hop_us") or {}
    wake = (report.get("timer_floor") or {}).get("latency_us") or {}
    if None not in (hop.get("p50"), hop.get("p99"), wake.get("p99")):
        jit_limit = lim.center_jitter_floor_ratio * (
            wake["p99"] + hop["p99"] - hop["p50"]) / 1e3
        jit_text = (f"<= {jit_limit:.3f} ms = {lim.center_jitter_floor_ratio:g} x (timer "
                    f"floor p99 + transport floor p99 - p50) ({top})")
    else:
        jit_limit = lim.center_jitter_p99_ms
        jit_text = f"<= {jit_limit} ms ({top}; no floors measured)"
    missing = f"{top} absent from the log" if top else ""
    out["center_target_jitter_p99_ms"] = _target(
        None if na or p99 is None else p99 <= jit_limit, p99, jit_text, note or missing,
        applies=not na)
    out["center_target_jitter_max_ms"] = _target(
        None if na or mx is None else mx <= lim.center_jitter_max_ms, mx,
        f"<= {lim.center_jitter_max_ms} ms ({top})", note or missing, applies=not na)
    log_misses = {n: m["deadline_misses"] for n, m in msgs.items() if m.get("deadline_misses")}
    nodes = report.get("nodes", {})
    controller_dbc = {d for n in cfg.controller_nodes for d in DBC_NODES[n]}
    node_misses = {n: v["deadline_misses_last"] for n, v in nodes.items()
                   if v.get("deadline_misses_last") and n in controller_dbc}
    # the plant's own 1 ms tick lateness (simulator, not system under test): reported only
    plant_late = {n: v["deadline_misses_last"] for n, v in nodes.items()
                  if v.get("deadline_misses_last") and n not in controller_dbc}
    total = sum(log_misses.values()) + sum(node_misses.values())
    out["deadline_misses"] = _target(None if not realtime else total == 0,
                                     {"total": total, "log_gaps": log_misses,
                                      "controller_reported": node_misses,
                                      "plant_ticks_late": plant_late},
                                     "== 0 (gaps > 1.5 periods in the log, controller "
                                     "Status DeadlineMisses)", rt_note, applies=realtime)
    chains = report.get("chains", {})
    s2c_name = "sensor_to_central_command" if cfg.controller.startswith("centralized") else (
        "sensor_to_command")
    s2c = _chain_p99_ms(chains, s2c_name)
    c2a = _chain_p99_ms(chains, "command_to_applied")
    if hop.get("p99") is not None:
        s2c_limit = lim.sensor_to_command_floor_ratio * hop["p99"] / 1e3
        s2c_text = (f"<= {s2c_limit:.3f} ms = {lim.sensor_to_command_floor_ratio:g} x "
                    f"transport floor p99 ({s2c_name}, worst wheel)")
    else:
        s2c_limit = lim.sensor_to_command_p99_ms
        s2c_text = f"<= {s2c_limit} ms ({s2c_name}, worst wheel; no floor measured)"
    commanded = bool(cfg.controller_nodes)
    no_chain = rt_note or ("" if commanded else "no controller (passive)")
    out["sensor_to_command_p99_ms"] = _target(
        None if s2c is None or not realtime else s2c <= s2c_limit, s2c, s2c_text,
        no_chain or f"no {s2c_name} chain in the log", applies=realtime and commanded)
    out["command_to_applied_p99_ms"] = _target(
        None if c2a is None or not realtime else c2a <= lim.command_to_applied_p99_ms, c2a,
        f"<= {lim.command_to_applied_p99_ms} ms (worst wheel)",
        no_chain or "no command_to_applied chain in the log", applies=realtime and commanded)
    lost = {n: m["lost_frames"] for n, m in msgs.items() if m.get("lost_frames")}
    crc = {n: m["crc_errors"] for n, m in msgs.items() if m.get("crc_errors")}
    out["lost_frames"] = _target(not lost and not crc,
                                 {"total": sum(lost.values()), "by_message": lost,
                                  "crc_errors": crc}, "== 0 (and no CRC errors)")
    procs = report.get("processes", {})
    cpu = {n: p.get("cpu_percent_run") for n, p in procs.items()
           if n in cfg.controller_nodes and not p.get("external")}
    known = [v for v in cpu.values() if v is not None]
    started = [n for n in cfg.controller_nodes if n not in cfg.external]
    unmeasured = [n for n in started if cpu.get(n) is None]
    out["controller_cpu_percent"] = _target(
        None if not realtime or not known else
        max(known) < lim.controller_cpu_percent and not unmeasured,
        cpu, f"< {lim.controller_cpu_percent} % of one core each (road start to plant exit)",
        rt_note or (f"no CPU figure for {', '.join(unmeasured)}" if unmeasured else "")
        or ("" if started else "no controller started by the harness"),
        applies=realtime and bool(started))
    sched = report.get("schedule", {})
    out["slot_misses"] = _target(
        None if not realtime or "total_misses" not in sched else sched["total_misses"] == 0,
        sched.get("total_misses"), "== 0 (frames logged outside their LET window)",
        rt_note or sched.get("note", "no schedule check"), applies=realtime)
    let = report.get("let", {})
    out["let_misses"] = _target(
        None if not realtime else let.get("miss_count", 0) == 0, let.get("miss_count"),
        "== 0 (frames the nodes received after their give-up instant, or never)", rt_note,
        applies=realtime)
    cov = report.get("coverage") or {}
    out["log_coverage"] = _target(
        cov.get("passed"), {"total": len(cov.get("missing", [])),
                            "missing": cov.get("missing", [])},
        f">= {100 * MIN_CYCLE_FRACTION:g} % of the complete cycles for every control-rate "
        "message the run's nodes send, and for each wheel's sensor -> command chain",
        "; ".join(cov.get("missing", [])[:4]) or ("" if cov else "no coverage section"))
    records = cov.get("let_records") or {}
    out["let_records"] = _target(
        None if not commanded or not records else not records.get("missing"),
        {"total": len(records.get("missing") or []), "missing": records.get("missing"),
         "present": records.get("present")},
        "every controller node and wheel ECU leaves its LET record",
        "; ".join(records.get("missing") or []) or ("" if commanded else
                                                   "no controller (passive)"),
        applies=commanded)
    obs = cov.get("observer") or {}
    out["let_observer"] = _target(
        obs.get("passed") if realtime and commanded else None,
        {"total": obs.get("disagreements"), "checked": obs.get("checked"),
         "by_kind": obs.get("by_kind"), "listed": obs.get("listed")},
        f"the logger's receive times agree with every recorded miss (tolerance "
        f"{obs.get('tolerance_ms', OBSERVER_TOLERANCE_NS / 1e6):g} ms at each give-up "
        "instant)", rt_note or ("" if commanded else "no controller (passive)")
        or obs.get("note", "") or ("" if obs.get("checked") else "no frames checked"),
        applies=realtime and commanded)
    explained = let.get("explained")
    vs = let.get("vs_offline") or {}
    off = report.get("offline", {})
    compared_offline = not off.get("skipped")
    share = let.get("missed_cycle_fraction")
    inconclusive = share is not None and share > MAX_MISSED_CYCLE_FRACTION
    out["offline_bytes"] = _target(
        False if inconclusive else explained, f"{vs.get('equal', 0)}/{vs.get('compared', 0)}",
        "commands and targets equal to offline in every complete cycle (with misses: equal "
        "to offline re-simulated with them, at most "
        f"{100 * MAX_MISSED_CYCLE_FRACTION:g} % of the cycles missed)",
        (f"inconclusive: {100 * share:.1f} % of the cycles had a miss" if inconclusive
         else "") or ("" if compared_offline else "no offline comparison (--no-offline)")
        or ("" if commanded else "no controller (passive): no commands to compare")
        or ("" if explained is not None else "no offline comparison"),
        applies=compared_offline and commanded)
    if inconclusive:
        out["offline_bytes"]["verdict"] = "inconclusive"
    worst = off.get("max_abs_rms_difference_percent")
    out["ride_vs_offline_percent"] = _target(
        None if worst is None else worst <= lim.ride_difference_percent, worst,
        f"<= {lim.ride_difference_percent} % (rms of {', '.join(RIDE_GATED_SIGNALS)} and "
        "Wk-weighted driver rms when available)",
        "" if compared_offline else "no offline comparison (--no-offline)",
        applies=compared_offline)
    verdicts = [t["pass"] for t in out.values() if t["pass"] is not None]
    out["all_pass"] = all(verdicts) if verdicts else None
    return out


# -- the report ----------------------------------------------------------------------


def _load_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


RUN_STATUSES = ("completed", "crashed", "interrupted")


def run_section(out_dir: Path, run: Mapping[str, Any] | None, cfg: RunConfig,
                plant_result: Mapping[str, Any] | None, frames: int) -> dict[str, Any]:
    """``report.run``: how the run ended (``status`` completed, crashed or interrupted).

    ``run`` is what the orchestrator saw; without it (``--report-only``) the run's
    ``nodes/processes.json``, else the plant's own result (``completed`` flag) decides.
    """
    info = dict(run) if run else dict(_load_json(node_dir(out_dir) / PROCESSES_NAME) or {})
    status = info.get("status")
    if status == "ok":  # processes.json of older runs
        status = "completed"
    if status not in RUN_STATUSES:
        status = "completed" if plant_result and plant_result.get("completed") else "crashed"
        info.setdefault("message", "no processes.json: status from plant_result.json")
    sim_s = info.get("sim_s")
    if sim_s is None and plant_result:
        sim_s = plant_result.get("steps", 0) * plant_result.get("plant_dt_s", 0.001)
    return {"status": status, "message": str(info.get("message") or "").split("\n")[0],
            "failed_node": info.get("failed_node"), "simulated_s": sim_s,
            "requested_duration_s": cfg.duration_s, "frames_logged": frames}


def run_verdict(run: Mapping[str, Any]) -> tuple[bool, str]:
    """(may the targets pass, why not): never for a crashed, interrupted or empty run."""
    if run["status"] != "completed":
        return False, f"the run {run['status']}: {run['message'] or 'no details'}"
    if not run["frames_logged"]:
        return False, "the log holds no frames"
    return True, ""


def run_config_of(out_dir: Path, mcap_path: Path) -> RunConfig:
    """The run's configuration: RUN/nodes/run_config.json, else the log's metadata."""
    data = _load_json(node_dir(out_dir) / RUN_CONFIG_NAME)
    if data is None:
        meta = read_metadata(mcap_path).get("fourwics.run", {})
        text = meta.get("run_config") or meta.get("config")
        data = json.loads(text) if text else {}
    return RunConfig.from_dict(data)


def build_report(out_dir: str | Path, *, reference: OfflineReference | None = None,
                 processes: Mapping[str, Any] | None = None,
                 limits: TargetLimits | None = None,
                 run: Mapping[str, Any] | None = None) -> tuple[dict[str, Any], TimingResult,
                                                                BodySeries,
                                                                dict[str, np.ndarray] | None]:
    """Analyse ``out_dir/run.mcap``; returns (report, timing result, HIL body series,
    offline body series or None). ``reference``: the offline reference run to compare with
    (None: none); ``run``: the orchestrator's outcome (status, message, failed_node,
    sim_s), see :func:`run_section`."""
    out = Path(out_dir)
    internals = node_dir(out)
    mcap_path = out / "run.mcap"
    if not mcap_path.is_file():
        raise ValueError(f"no log {mcap_path}: the logger did not write one")
    cfg = run_config_of(out, mcap_path)
    fa = read_frame_arrays(mcap_path)
    timing = analyze_arrays(fa, config=TimingConfig(bus_name=cfg.bus,
                                                    bitrate_bps=bus_bitrate(cfg.bus)))
    t = timing.report
    plant_result = _load_json(internals / "plant_result.json")
    if processes is None:
        procs_file = _load_json(internals / PROCESSES_NAME)
        processes = procs_file.get("processes", {}) if procs_file else {}
    processes = {name: dict(p) for name, p in processes.items()}
    for name, p in processes.items():
        stats = _load_json(internals / f"{name}.stats.json")  # written by each node at exit
        if stats is not None:
            p["node_stats"] = stats
    hil = body_series(fa, realtime=cfg.clock == "realtime")
    realtime = cfg.clock == "realtime"
    security = security_section(cfg, plant_result)
    base = reference
    if base is not None:  # the twin authenticates with the trips the run's sources used
        def reference(c: RunConfig, m: tuple[tuple[str, int, str], ...]) -> OfflineTwin:
            return base(c, m, security["trips"])
    twin: OfflineTwin | None = None
    if reference is not None and hil.cycles > 1:
        twin = reference(cfg, ())
    ride, offline = ride_comparison(hil, twin.body if twin else {},
                                    twin.plant_rate if twin else None, plant_result)
    if twin is None:
        offline = {"skipped": True, "samples_compared": 0}
    let = let_section(cfg, fa, processes, plant_result, twin, reference)
    if let.get("offline_with_misses_ride") is not None:
        offline["with_misses"] = let.pop("offline_with_misses_ride")
    # the slots of the run's own LET table (D_apply, schedule); lockstep has no wall slots
    schedule = _slot_check(fa, run_slots(cfg)) if realtime else t["schedule"]
    report: dict[str, Any] = {
        "run": run_section(out, run, cfg, plant_result, int(t["frames_total"])),
        "config": {**json.loads(cfg.to_json()),
                   "run_metadata": read_metadata(mcap_path).get("fourwics.run", {})},
        "frames_total": t["frames_total"],
        "duration_s": t["duration_s"],
        "log": t["log"],
        "messages": t["messages"],
        "chains": t["chains"],
        "transport_floor": floor_section(_load_json(internals / TRANSPORT_FLOOR_NAME),
                                         t["chains"]),
        "timer_floor": timer_section(_load_json(internals / TIMER_FLOOR_NAME)),
        "bus_load": t["bus_load"],
        "schedule": {**schedule, "mode": cfg.schedule},
        "let": let,
        "nodes": t["nodes"],
        "unknown_ids": t["unknown_ids"],
        "absent_messages": t["absent_messages"],
        "ride": ride,
        "offline": offline,
        "security": security,
        "processes": dict(processes),
        "lockstep": _lockstep_stats(plant_result, cfg),
        "plant": {k: v for k, v in (plant_result or {}).items()
                  if not isinstance(v, list | dict) or k in ("events", "commands", "counts")},
    }
    report["coverage"] = coverage_section(cfg, fa, t["chains"], report["processes"],
                                          plant_result)
    report["realtime"] = realtime_section(report["processes"], cfg)
    report["targets"] = evaluate_targets(report, cfg, limits)
    may_pass, why = run_verdict(report["run"])
    if not may_pass:
        report["targets"]["all_pass"] = False
        report["targets"]["all_pass_note"] = why
    return report, timing, hil, twin.body if twin is not None else None


def realtime_section(processes: Mapping[str, Any], cfg: RunConfig) -> dict[str, Any]:
    """``report.realtime``: per node the SCHED_FIFO priority and CPUs it got (node table
    order: by chain position), and whether the run fell back to plain scheduling."""
    nodes: dict[str, Any] = {}
    for name, p in processes.items():
        rt = (p.get("node_stats") or {}).get("realtime")
        if rt:
            nodes[name] = {"sched_fifo_priority": rt.get("sched_fifo_priority", 0),
                           "affinity": rt.get("affinity", []), "notes": rt.get("notes", [])}
    asked = cfg.clock == "realtime" and cfg.realtime_priority > 0
    fifo = [n for n, v in nodes.items() if v["sched_fifo_priority"]]
    if not asked:
        mode = "plain scheduling (not asked: --rt-priority 0 or lockstep)"
    elif nodes and len(fifo) == len(nodes):
        mode = "SCHED_FIFO"
    elif fifo:
        mode = "partly SCHED_FIFO (" + ", ".join(sorted(set(nodes) - set(fifo))) + " plain)"
    else:
        mode = "plain scheduling (SCHED_FIFO not permitted here)" if nodes else "unknown"
    return {"mode": mode, "base_priority": cfg.realtime_priority,
            "cpu_affinity": cfg.cpu_affinity or "none", "nodes": nodes}


FLOOR_CHAINS = ("sensor_to_command", "sensor_to_central_command", "command_to_applied")


def floor_section(floor: Mapping[str, Any] | None,
                  chains: Mapping[str, Any]) -> dict[str, Any]:
    """``report.transport_floor``: the floor measured before the run and each chain's p99
    against the floor's one-hop p99 (``ratio_to_floor_p99``, per wheel and worst)."""
    if not floor:
        return {"measured": False, "note": f"no {TRANSPORT_FLOOR_NAME} (run without a floor)"}
    out: dict[str, Any] = {"measured": True, **dict(floor)}
    hop = floor.get("one_hop_us") or {}
    ref = hop.get("p99")
    ratios: dict[str, Any] = {}
    for name in FLOOR_CHAINS:
        per = {w: (v["p99_us"] / ref if ref and v.get("p99_us") is not None else None)
               for w, v in chains.get(name, {}).items()}
        if per:
            known = [r for r in per.values() if r is not None]
            ratios[name] = {"by_wheel": per, "worst": max(known) if known else None}
    out["ratio_to_floor_p99"] = ratios
    return out


def timer_section(floor: Mapping[str, Any] | None) -> dict[str, Any]:
    """``report.timer_floor``: the wake-up latency measured before the run."""
    if not floor or not floor.get("latency_us"):
        return {"measured": False, "note": (floor or {}).get("error")
                or f"no {TIMER_FLOOR_NAME} (run without a timer floor)"}
    return {"measured": True, **dict(floor)}


MISSES_IN_REPORT = 1000  # misses listed in report.json (all are in the nodes' stats)


def run_calibration(cfg: RunConfig) -> Calibration | None:
    """The calibration run ``cfg`` ran on (None: passive)."""
    return controller_calibration(cfg.controller, load_params(cfg.params_path),
                                  cfg.calibration_4wics if calibration_kind(cfg.controller)
                                  == "4wics" else cfg.calibration_centralized)


def run_let(cfg: RunConfig) -> LetTable:
    """The LET table run ``cfg`` ran on: its calibration's period and D_apply, its
    schedule (passive: the DBC period and the default D_apply)."""
    cal = run_calibration(cfg)
    if cal is None:
        return let_table(codec.get_database().spec("WheelSensor_FR").cycle_time_ns,
                         round(DEFAULT_APPLY_DELAY_S * 1e9), cfg.schedule)
    return let_table(cal.control_period_ns, cal.apply_delay_ns, cfg.schedule)


def _quantiles_ms(values_us: Any) -> dict[str, Any]:
    a = np.asarray(values_us, dtype=np.float64)
    return {"n": int(a.size), "p50": percentile(a, 50, 1e-3), "p99": percentile(a, 99, 1e-3),
            "p99.9": percentile(a, 99.9, 1e-3), "max": percentile(a, 100, 1e-3)}


def arrival_section(table: LetTable, fa: FrameArrays,
                    plant_result: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """Real time: when each wheel's command arrived after its cycle's instant (the plant's
    receive stamps: p50, p99, p99.9, max, ms), every control-rate message's latest arrival
    in the log, and the smallest D_apply this run would have met with 0 misses
    (:func:`hil.analysis.let.smallest_apply_delay_ns`; the logger's receive times stand
    for the other receivers', the commands' are the plant's own)."""
    t0 = (plant_result or {}).get("t0_epoch_ns")
    if t0 is None:
        return None
    arrivals = arrival_offsets_ns(fa, table.messages(), table.period_ns, int(t0))
    latest = {m: int(a.max()) for m, a in arrivals.items() if a.size}
    per_wheel = {}
    for msg, us in ((plant_result or {}).get("command_arrival_us") or {}).items():
        per_wheel[msg] = _quantiles_ms(us)
        if us:
            latest[msg] = max(latest.get(msg, 0), int(max(us)) * 1000)
    d = smallest_apply_delay_ns(latest, table.period_ns, table.schedule)
    return {"command_arrival_ms": per_wheel,
            "latest_arrival_ms": {m: v / 1e6 for m, v in sorted(latest.items())},
            "smallest_apply_delay_ms": None if d is None else d / 1e6,
            "smallest_apply_delay_note": (
                "the smallest whole-ms D_apply whose LET windows (same schedule, "
                "releases from the DBC) every frame of this run fell in: the latest arrival "
                "of each message after its cycle's instant (logger receive times; commands: "
                "the plant's receive stamps) before its earliest give-up instant")}


def _slot_check(fa: FrameArrays, slots: dict[str, Slot]) -> dict[str, Any]:
    db = codec.get_database()
    times = {n: np.sort(fa.log_time_ns[(fa.arbitration_id == db.spec(n).frame_id)
                                       & ~fa.is_extended & ~fa.is_error_frame])
             for n in slots}
    return slot_report(times, slots)


def run_slots(cfg: RunConfig) -> dict[str, Slot]:
    """The slots (LET windows) of run ``cfg``."""
    table = run_let(cfg)
    return schedule_table(apply_delay_ns=table.apply_delay_ns, schedule=cfg.schedule)


def run_cycles(cfg: RunConfig, plant_result: Mapping[str, Any] | None, period_ns: int) -> int:
    """The run's control cycles: the plant's count, else the requested duration's."""
    cycles = (plant_result or {}).get("cycles")
    if isinstance(cycles, int) and cycles >= 0:
        return cycles
    return round(cfg.duration_s * 1e9 / period_ns)


def let_records(cfg: RunConfig, processes: Mapping[str, Any],
                plant_result: Mapping[str, Any] | None) -> tuple[dict[str, Any], list[str]]:
    """The LET records of the run's receivers by DBC node (the controller nodes' stats,
    the plant's wheel ECUs) and one line per record that is missing: every controller
    node the harness started must leave one (an ``--external`` node's are its own), and
    so must each wheel ECU when a controller commands it."""
    records: dict[str, Any] = {}
    missing: list[str] = []
    for name in cfg.controller_nodes:
        let = ((processes.get(name) or {}).get("node_stats") or {}).get("let")
        if let:
            records[str(let.get("node"))] = let
        elif name not in cfg.external:
            missing.append(f"{name}: no LET record (nodes/{name}.stats.json 'let')")
    wheels = ((plant_result or {}).get("let") or {}).get("wheels") or {}
    for dbc in DBC_NODES["plant"]:
        if not dbc.startswith("WHEEL_"):
            continue
        if dbc in wheels:
            records[dbc] = wheels[dbc]
        elif cfg.controller_nodes:
            missing.append(f"{dbc}: no LET record (plant_result.json 'let')")
    return records, missing


def coverage_section(cfg: RunConfig, fa: FrameArrays, chains: Mapping[str, Any],
                     processes: Mapping[str, Any],
                     plant_result: Mapping[str, Any] | None) -> dict[str, Any]:
    """``report.coverage``: the control-rate messages the run's nodes send, cycle by
    cycle in the log, each wheel's sensor -> command chain, the LET records, and (real
    time) the independent observer of the records' misses (:mod:`hil.analysis.coverage`)."""
    table = run_let(cfg)
    realtime = cfg.clock == "realtime"
    n = run_cycles(cfg, plant_result, table.period_ns)
    senders = [d for node in ("plant", *cfg.controller_nodes) for d in DBC_NODES[node]]
    expected = expected_messages(table, senders)
    t0 = (plant_result or {}).get("t0_epoch_ns")
    # real time with the plant's cycle-0 instant: one pass over the log gives each
    # message's cycles (the coverage) and arrivals (the observer)
    arrivals = (arrivals_by_cycle(fa, expected, table.period_ns, int(t0))
                if realtime and t0 is not None else None)
    cycles: dict[str, Iterable[int]]
    if arrivals is not None:
        cycles = {m: a.keys() for m, a in arrivals.items() if a}
    else:
        frames = frames_by_cycle(fa, expected, period_ns=table.period_ns if realtime else None)
        cycles = {m: f.keys() for m, f in frames.items()}
    chain = ("sensor_to_central_command" if cfg.controller.startswith("centralized")
             else "sensor_to_command")
    counts: dict[str, dict[str, int]] = {}
    if cfg.controller_nodes:
        counts[chain] = {w: int(v.get("count") or 0) for w, v in chains.get(chain, {}).items()}
    out = coverage(cycles, expected, n, counts)
    if cfg.controller_nodes and not counts[chain]:
        out["missing"].append(f"chain {chain}: absent from the log")
        out["passed"] = False
    records, missing_records = let_records(cfg, processes, plant_result)
    out["let_records"] = {"present": sorted(records), "missing": missing_records}
    if arrivals is not None:
        out["observer"] = observe_misses(table, arrivals, records, expected, n)
    elif realtime:
        out["observer"] = {"passed": False, "note": "no cycle-0 instant (plant_result.json "
                           "t0_epoch_ns): the misses cannot be checked"}
    return out


def let_section(cfg: RunConfig, fa: FrameArrays, processes: Mapping[str, Any],
                plant_result: Mapping[str, Any] | None, twin: OfflineTwin | None,
                reference: OfflineReference | None) -> dict[str, Any]:
    """``report.let``: the LET instants of the run, every miss the nodes recorded
    (cycle, frame, lateness), and the commands and targets of the log compared byte for
    byte, cycle by cycle, with the offline run and with the offline run re-simulated
    with exactly those misses (see :mod:`hil.analysis.let`)."""
    table = run_let(cfg)
    cal = run_calibration(cfg)
    misses = collect_misses({n: p.get("node_stats") for n, p in processes.items()},
                            plant_result)
    by_frame: dict[str, int] = {}
    for m in misses:
        by_frame[m["frame"]] = by_frame.get(m["frame"], 0) + 1
    first_miss = misses[0]["cycle"] if misses else None
    out: dict[str, Any] = {
        "apply_delay_ms": table.apply_delay_ns / 1e6, "schedule": table.schedule,
        "design_input_delay_ms": None if cal is None else cal.design_input_delay_s * 1e3,
        "delay_warning": None if cal is None else delay_warning(
            cal.calibration_version, cal.apply_delay_s, cal.design_input_delay_s),
        "windows_ms": {m: [r / 1e6, e / 1e6] for m in table.messages()
                       for r, e in (table.window_ns(m),)},
        "miss_count": len(misses), "misses_by_frame": by_frame, "first_miss_cycle": first_miss,
        "misses": misses[:MISSES_IN_REPORT], "misses_listed": min(len(misses), MISSES_IN_REPORT),
    }
    if cfg.clock == "realtime":
        out["arrival"] = arrival_section(table, fa, plant_result)
    if twin is None:
        out["explained"] = None
        return out
    t0 = (plant_result or {}).get("t0_epoch_ns")
    run_frames = frames_by_cycle(fa, period_ns=table.period_ns
                                 if cfg.clock == "realtime" else None,
                                 t0_ns=None if t0 is None else int(t0))
    n_cycles = run_cycles(cfg, plant_result, table.period_ns)
    vs = out["vs_offline"] = compare_frames(run_frames, twin.frames, n_cycles)
    missed = len({m["cycle"] for m in misses})
    out["missed_cycle_fraction"] = missed / n_cycles if n_cycles else None
    if not misses:
        out["explained"] = vs["identical"]
        return out
    if reference is not None:
        again = reference(cfg, miss_keys(misses))
        with_m = out["vs_offline_with_misses"] = compare_frames(run_frames, again.frames,
                                                                n_cycles)
        first = vs["first_differing_cycle"]
        out["explained"] = with_m["identical"] and (first is None or first >= first_miss)
        hil = body_series(fa, realtime=cfg.clock == "realtime")
        out["offline_with_misses_ride"] = ride_comparison(
            hil, again.body, again.plant_rate, plant_result)[1]
    return out


def _lockstep_stats(plant_result: Mapping[str, Any] | None, cfg: RunConfig) -> dict[str, Any]:
    out: dict[str, Any] = {"clock": cfg.clock}
    if plant_result:
        for key in ("lockstep", "lockstep_stats"):
            if isinstance(plant_result.get(key), Mapping):
                out.update(plant_result[key])
        for key in ("lockstep_timeouts", "cycles"):
            if key in plant_result:
                out[key] = plant_result[key]
    return out


def write_report(out_dir: str | Path, *, reference: OfflineReference | None = None,
                 processes: Mapping[str, Any] | None = None, plots: bool = True,
                 limits: TargetLimits | None = None,
                 run: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Build the report and write report.json, report.md and plots/*.png into ``out_dir``."""
    out = Path(out_dir)
    report, timing, hil, off = build_report(out, reference=reference,
                                            processes=processes, limits=limits, run=run)
    if plots:
        report["plots"] = [str(p.relative_to(out)) for p in
                           write_plots(out / "plots", timing, hil, off)]
    (out / "report.json").write_text(json.dumps(report, indent=1, default=_json_default) + "\n")
    (out / "report.md").write_text(markdown_report(report, timing))
    return report


def write_no_log_report(out_dir: str | Path, run: Mapping[str, Any],
                        processes: Mapping[str, Any], reason: str) -> dict[str, Any]:
    """report.json/report.md of a run whose log cannot be read (or was never written)."""
    out = Path(out_dir)
    status = str(run["status"]) if run.get("status") in RUN_STATUSES else "crashed"
    info = {"status": status, "message": str(run.get("message") or reason).split("\n")[0],
            "failed_node": run.get("failed_node"), "simulated_s": run.get("sim_s"),
            "requested_duration_s": run.get("duration_s"), "frames_logged": 0}
    report = {"run": info, "log_error": reason, "processes": dict(processes),
              "targets": {"all_pass": False, "all_pass_note": f"no usable log: {reason}"}}
    (out / "report.json").write_text(json.dumps(report, indent=1, default=_json_default) + "\n")
    lines = ["# HIL run without a usable log", "",
             f"**Run {status.upper()}: the targets are not met**: {info['message']}.",
             f"No report from the log: {reason}.", "", "| node | exit code |", "|---|---:|"]
    lines += [f"| {n} | {'external' if p.get('external') else p.get('exit_code')} |"
              for n, p in processes.items()]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return report


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# -- text ----------------------------------------------------------------------------


def _f(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _verdict(passed: bool | None) -> str:
    return {True: "PASS", False: "FAIL", None: "n/a"}[passed]


def _target_value(t: Mapping[str, Any]) -> str:
    v = t["value"]
    if isinstance(v, dict):
        if "total" in v:
            return str(v["total"])
        vals = {k: x for k, x in v.items() if isinstance(x, int | float)}
        return ", ".join(f"{k} {x:.1f}" for k, x in vals.items()) if vals else "-"
    return _f(v)


def security_section(cfg: RunConfig, plant_result: Mapping[str, Any] | None
                     ) -> dict[str, Any]:
    """``report.security``: what keys protected the run (public development keys are
    named so), where the ECUs' freshness state is, the sensor ECUs' trip counters and
    the frames received with a wheel's own sensor ID."""
    sec = (plant_result or {}).get("secoc") or {}
    return {"keys": cfg.keys_label, "development_keys": cfg.development_keys,
            "keys_path": cfg.keys_path, "state_dir": cfg.state_dir,
            "trips": dict(sec.get("trips") or {}),
            "spoofed_sensors": sec.get("spoofed_sensors")}


def status_lines(report: Mapping[str, Any]) -> list[str]:
    """The first lines of report.md: how the run ended, simulated vs requested time."""
    run = report["run"]
    sim = run.get("simulated_s")
    sim_text = "-" if sim is None else f"{sim:.1f}"
    done = f"simulated {sim_text} s of {run['requested_duration_s']:g} s requested"
    warn = ([f"**{DEVELOPMENT_WARNING}**"] if report.get("security", {}).get(
        "development_keys") else [])
    if run["status"] == "completed" and run["frames_logged"]:
        return [*warn, f"**Run completed**: {done}."]
    why = report["targets"].get("all_pass_note") or run["message"]
    return [*warn, f"**Run {run['status'].upper()}: the targets are not met**: {why}.",
            f"Only {done}; {run['frames_logged']} frames logged. Figures below cover "
            "what was logged and are not a result."]


def summary_lines(report: Mapping[str, Any]) -> list[str]:
    """A short summary of targets, ride comparison and processes (for the console)."""
    cfg = report["config"]
    lines = [f"HIL {cfg['scenario']} / {cfg['controller']} / {cfg['clock']} "
             f"({report['run']['status']}): "
             f"{report['frames_total']} frames over {report['duration_s']:.1f} s, "
             f"{report['ride'].get('cycles', 0)} control cycles"]
    if report.get("security", {}).get("development_keys"):
        lines.append(f"  {DEVELOPMENT_WARNING}")
    for name, t in report["targets"].items():
        if not isinstance(t, Mapping):  # all_pass, all_pass_note
            continue
        lines.append(f"  {_verdict(t['pass']):<4} {name:<30} {_target_value(t):<24} "
                     f"({t['limit']})")
    lines.append(f"  targets: {_verdict(report['targets']['all_pass'])}")
    lines += ["  " + line for line in delay_lines(report.get("let", {}))]
    procs = report.get("processes", {})
    cpu = [f"{n} {p['cpu_percent_run']:.1f}%" for n, p in procs.items()
           if p.get("cpu_percent_run") is not None]
    if cpu:
        lines.append("  CPU (% of one core, road start to plant exit): " + ", ".join(cpu))
    return lines


def markdown_report(report: Mapping[str, Any], timing: TimingResult) -> str:
    """report.md: targets, processes, ride vs offline, then the timing tables."""
    from hil.reports.timing import markdown_report as timing_markdown

    cfg = report["config"]
    out = [
        f"# HIL run: {cfg['scenario']}, {cfg['controller']}, {cfg['clock']} clock",
        "",
        *status_lines(report),
        "",
        f"- bus: `{cfg['bus']}`, seed {cfg['seed']}, "
        f"external nodes: {', '.join(cfg['external']) or 'none'}",
        f"- frames logged: {report['frames_total']} over {report['duration_s']:.2f} s; "
        f"log closed cleanly: {report['log']['closed_cleanly']}",
        "",
        "## Targets",
        "",
        "| target | result | measured | limit | note |",
        "|---|---|---|---|---|",
    ]
    for name, t in report["targets"].items():
        if isinstance(t, Mapping):
            out.append(f"| {name} | {_verdict(t['pass'])} | {_target_value(t)} | {t['limit']} "
                       f"| {t.get('note', '')} |")
    out += ["", f"All applicable targets: **{_verdict(report['targets']['all_pass'])}**", "",
            "## Processes", "",
            "| node | exit code | CPU s (life) | CPU s (run) | CPU % of one core (run) "
            "| max RSS MB |",
            "|---|---:|---:|---:|---:|---:|"]
    for name, p in report.get("processes", {}).items():
        if p.get("external"):
            out.append(f"| {name} | external | - | - | - | - |")
            continue
        rss = p.get("max_rss_kb")
        out.append(f"| {name} | {p.get('exit_code')} | {_f(p.get('cpu_s'), 2)} | "
                   f"{_f(p.get('cpu_s_run'), 2)} | {_f(p.get('cpu_percent_run'), 1)} | "
                   f"{_f(None if rss is None else rss / 1024, 0)} |")
    ride, off = report["ride"], report.get("offline", {})
    out += ["", "## Ride (50 Hz body signals from the log) vs offline", "",
            f"Cycles: {ride.get('cycles')}, samples compared: {off.get('samples_compared')}. "
            f"{ride.get('weighted_rms_note', '')}", "",
            "These RMS values are over the 50 Hz samples the plant sent in BodyImu1/2 (what "
            "the controllers see), and the offline run is sampled at the same instants. "
            "`fourwics sim` gives RMS over the 1 kHz plant signal, which also holds what "
            "happens between the samples, so its numbers for the same run differ slightly.",
            "",
            "| signal | HIL rms | offline rms | diff % | HIL peak | offline peak | diff % "
            "| max sample diff |",
            "|---|---:|---:|---:|---:|---:|---:|---:|"]
    om = off.get("metrics", {})
    hm = off.get("hil_metrics_same_samples", ride)
    dp = off.get("difference_percent", {})
    for sig in BODY_SIGNALS:
        if sig not in hm.get("rms", {}):
            continue
        out.append(
            f"| {sig} | {_f(hm['rms'].get(sig), 4)} | {_f(om.get('rms', {}).get(sig), 4)} | "
            f"{_f(dp.get('rms', {}).get(sig), 2)} | {_f(hm['peak'].get(sig), 4)} | "
            f"{_f(om.get('peak', {}).get(sig), 4)} | {_f(dp.get('peak', {}).get(sig), 2)} | "
            f"{_f(off.get('max_abs_sample_difference', {}).get(sig), 4)} |")
    if "weighted_rms_driver" in dp:
        out.append(f"| driver Wk (plant rate) | {_f(ride.get('weighted_rms_driver'), 4)} | "
                   f"{_f(off.get('weighted_rms_driver'), 4)} | "
                   f"{_f(dp.get('weighted_rms_driver'), 2)} | | | | |")
    wm = off.get("with_misses")
    if wm and wm.get("max_abs_rms_difference_percent") is not None:
        out += ["", "Offline re-simulated with the run's LET misses: largest |rms "
                f"difference| {wm['max_abs_rms_difference_percent']:.2f} %."]
    if off.get("max_abs_band_difference_percent") is not None:
        out += ["", f"Band RMS 1-10 Hz (driver, heave, pitch, roll): largest |difference| "
                f"{off['max_abs_band_difference_percent']:.2f} %."]
    out += ["", "## Apply delay and command arrival", "", *delay_lines(report.get("let", {}))]
    arr = (report.get("let") or {}).get("arrival")
    if arr:
        out += ["", "| command | frames | p50 ms | p99 ms | p99.9 ms | max ms |",
                "|---|---:|---:|---:|---:|---:|"]
        for m, q in arr["command_arrival_ms"].items():
            out.append(f"| {m} | {q['n']} | {_f(q['p50'])} | {_f(q['p99'])} | "
                       f"{_f(q['p99.9'])} | {_f(q['max'])} |")
        out += ["", "Arrival after the cycle's instant t_k (the plant's receive stamps). "
                + arr["smallest_apply_delay_note"] + "."]
    out += ["", *floor_lines(report.get("transport_floor", {}))]
    out += ["", *timer_lines(report.get("timer_floor", {}))]
    rt = report.get("realtime", {})
    if rt:
        out += ["", "## Real-time scheduling", "",
                f"{rt['mode']}; CPU affinity: {rt['cpu_affinity']}; schedule: "
                f"{report.get('schedule', {}).get('mode', '-')}.", "",
                "| node | SCHED_FIFO priority | CPUs | notes |", "|---|---:|---|---|"]
        for n, v in rt["nodes"].items():
            out.append(f"| {n} | {v['sched_fifo_priority'] or 'plain'} | "
                       f"{','.join(map(str, v['affinity'])) or 'any'} | "
                       f"{'; '.join(v['notes'])} |")
    plots = report.get("plots", [])
    if plots:
        out += ["", "## Plots", ""] + [f"- [{p}]({p})" for p in plots]
    body = timing_markdown(dict(timing.report), title="run.mcap")
    out += ["", "## Timing (from run.mcap)", ""]
    out += ["#" + line if line.startswith("#") else line for line in body.splitlines()[1:]]
    return "\n".join(out) + "\n"


# -- plots ---------------------------------------------------------------------------


def delay_lines(let: Mapping[str, Any]) -> list[str]:
    """D_apply as run, the delay the calibration was designed for (a warning when they
    differ), and the commands' latest arrival with the smallest D_apply they allow."""
    if "apply_delay_ms" not in let:
        return []
    design = let.get("design_input_delay_ms")
    lines = [f"D_apply {let['apply_delay_ms']:g} ms (calibration designed for "
             f"{'-' if design is None else f'{design:g}'} ms)"]
    if let.get("delay_warning"):
        lines.append(str(let["delay_warning"]))
    arr = let.get("arrival")
    if arr:
        latest = max((q["max"] for q in arr["command_arrival_ms"].values()
                      if q["max"] is not None), default=None)
        smallest = arr["smallest_apply_delay_ms"]
        lines.append(f"commands in by {_f(latest)} ms after t_k (latest, every wheel); the "
                     f"smallest D_apply this run would have met with 0 misses: "
                     f"{'none' if smallest is None else f'{smallest:g} ms'}")
    return lines


def floor_lines(floor: Mapping[str, Any]) -> list[str]:
    """report.md's transport-floor section: the floor and each chain's p99 against it."""
    out = ["## Transport floor (ping-pong before the run)", ""]
    hop = floor.get("one_hop_us") if floor.get("measured") else None
    if not hop or hop.get("p99") is None:
        return out + [f"Not measured: {floor.get('error') or floor.get('note', '-')}."]
    out += [f"One hop between two idle processes on `{floor.get('bus')}`: p50 "
            f"{hop['p50']:.0f} us, p99 {hop['p99']:.0f} us, max {hop['max']:.0f} us "
            f"({floor.get('answered')}/{floor.get('pings')} answered, SCHED_FIFO "
            f"{floor.get('priority') if floor.get('sched_fifo') else 'not applied'}).", "",
            "| chain | worst wheel p99 / floor p99 |", "|---|---:|"]
    for name, r in floor.get("ratio_to_floor_p99", {}).items():
        out.append(f"| {name} | {_f(r.get('worst'), 1)} |")
    return out


def timer_lines(floor: Mapping[str, Any]) -> list[str]:
    """report.md's timer-floor section."""
    out = ["## Timer floor (idle wake-ups before the run)", ""]
    lat = floor.get("latency_us") if floor.get("measured") else None
    if not lat or lat.get("p99") is None:
        return out + [f"Not measured: {floor.get('note', '-')}."]
    return out + [f"Wake-up latency of an idle process ({floor.get('wakeups')} wake-ups "
                  f"{_f(floor.get('interval_us'), 0)} us apart, SCHED_FIFO "
                  f"{floor.get('priority') if floor.get('sched_fifo') else 'not applied'}): "
                  f"p50 {lat['p50']:.0f} us, p99 {lat['p99']:.0f} us, p99.9 "
                  f"{_f(floor.get('p999_us'), 0)} us, max {lat['max']:.0f} us."]


def write_plots(directory: Path, timing: TimingResult, hil: BodySeries,
                offline: Mapping[str, np.ndarray] | None) -> list[Path]:
    """Latency, period and bus-load plots (from ``fourwics analyze``), the centre-target
    jitter histogram and the body accelerations HIL vs offline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hil.reports.timing import save_figure as _save
    from hil.reports.timing import write_plots as timing_plots

    directory.mkdir(parents=True, exist_ok=True)
    written = [p for p in timing_plots(timing, directory)
               if p.name.startswith(("latency_", "bus_load", "period_"))]
    for name in ("CenterTargetsZ", "CentralCmd_FR"):
        dt = timing.inter_arrival_ms.get(name)
        if dt is None or dt.size == 0:
            continue
        nominal = timing.report["messages"][name]["nominal_period_ms"] or 20.0
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.hist(dt - nominal, bins=100)
        ax.set_xlabel(f"inter-arrival - {nominal:g} ms [ms]")
        ax.set_ylabel("frames")
        ax.set_yscale("log")
        ax.set_title(f"Period jitter of {name}")
        written.append(_save(fig, directory / "center_target_jitter.png"))
        break
    if hil.values:
        names = [s for s in BODY_SIGNALS if s in hil.values]
        fig, axes = plt.subplots(len(names), 1, figsize=(9, 1.8 * len(names)), sharex=True)
        axes = np.atleast_1d(axes)
        for ax, sig in zip(axes, names, strict=True):
            v = hil.values[sig]
            t = np.arange(v.size) * CONTROL_PERIOD_S
            ax.plot(t, v, lw=0.8, label="HIL (CAN)")
            if offline is not None and sig in offline:
                o = np.asarray(offline[sig])[: v.size]
                ax.plot(t[: o.size], o, lw=0.8, ls="--", label="offline")
            ax.set_ylabel(sig, fontsize="small")
        axes[0].legend(fontsize="small", loc="upper right")
        axes[0].set_title("Body accelerations at 50 Hz (m/s^2, rad/s^2)")
        axes[-1].set_xlabel("simulated time t_k [s]")
        written.append(_save(fig, directory / "body_hil_vs_offline.png"))
    return written
