"""The fault campaign: every fault kind against a running 4WICS HIL session, judged.

Each :class:`FaultCase` is one fault on one wheel (FR unless the fault hits them all),
with what the design says must happen. The campaign runs the cases through the
orchestrator (:func:`hil.harness.orchestrator.run_hil`, frame faults in ``lockstep`` where the
fault is not about timing, ``realtime`` otherwise), then reads only public outputs:
the MCAP log (decoded with the project codec), ``plant_result.json`` (the wheel ECUs'
zero-force instants), the injectors' counts and the orchestrator's process outcome.

Per fault (a row of ``faults.json``):

* ``injected``: frames the injector changed, or rogue frames sent, or 1 per kill;
* ``rejected``: frames of the affected messages (and foreign ids) in the log, within
  the fault window, that a receiver's codec rejects (unknown id, DLC, CRC, range,
  repeated counter; the log is read without keys, so MAC failures are not in here);
* ``mac_rejected``: commands the wheel ECUs rejected because their MAC or freshness
  value did not verify (spoofed, replayed, late), from their WheelStatus counters;
* ``limit_violations``: commands the wheel ECUs' own gate rejected (not answering the
  wheel's latest sensor frame) or clamped (force, rate, Mode), same source
  (``wheel_gate`` splits them);
* ``time_to_safe_ms``: fault start to the affected wheel's safe state as the log or the
  plant observed it: its wheel ECU at zero force (the plant's record: a stale command,
  or three bad frames in a row), a ``LocalCmd`` with Mode HOLD/DECAY/PASSIVE or zero
  applied force in a ``WheelStatus``; None when the fault does not call for a safe state
  or nothing showed it (never inferred: such a case fails, ``safe_observed``);
* ``time_to_recover_ms``: fault end to the first ACTIVE command applied with force;
* ``max_travel_m``: largest |suspension deflection| of any wheel during the run;
* ``frames_lost``: frames missing from the log (alive counter gaps of messages the
  fault does not touch; a killed logger: frames after its last chunk);
* ``crashed_nodes``: nodes that exited unexpectedly (the killed one excepted);
* ``pass``: all the checks of the case (``checks`` lists each).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from firmware_py.comm.codec import Decoder, DecodeStatus, Mode, WheelFault, get_database
from firmware_py.comm.freshness import FreshnessConfig
from fourwics_contract import WHEELS
from hil.faults.run import FAULTS_RUN_NAME, fault_options, fault_summary
from hil.faults.schedule import ROGUE_LEAD_S
from hil.faults.spec import FaultSpec, parse_spec
from hil.harness.orchestrator import OrchestratorOptions, prepare_run, run_hil
from hil.harness.run_folder import MCAP_NAME, PROCESSES_NAME, node_dir
from hil.mcap_log.reader import iter_frames
from hil.runtime.config import RunConfig

SAFE_LIMIT_MS = 60.0  # 3 control cycles
TRAVEL_LIMIT_M = 0.1
RECOVER_LIMIT_MS = 200.0  # frame faults: back to control within 10 cycles of the end
RESTART_RECOVER_LIMIT_MS = 10000.0  # a restarted Python node: start-up, 1.5-9 s loaded here
CYCLE_S = 0.02
_COMM_FAULTS = int(WheelFault.COMMAND_TIMEOUT | WheelFault.CRC_ERROR | WheelFault.COUNTER_ERROR
                   | WheelFault.MAC_ERROR | WheelFault.COMMAND_REJECTED)
LOG_LOSS_LIMIT_S = 0.1  # a killed logger loses at most this much of the frames before it
COUNT_LAG_S = 0.1  # a wheel's count reaches the log with its next WheelStatus
# WheelStatus_x violation counters (6 bits, mod 64): the wheel ECU's own account
WHEEL_COUNTERS = {"mac_rejected": "MacRejects", "gate_rejected": "CmdRejects",
                  "clamped": "LimitedCmds"}
WHEEL_COUNT_MOD = 64


@dataclass(frozen=True)
class FaultCase:
    """One fault of the campaign. ``spec`` is a SPEC without start/dur (added per run)."""

    name: str
    spec: str
    clock: str  # lockstep or realtime
    wheel: str = "FR"
    needs_safe: bool = False  # the affected wheel must go safe within SAFE_LIMIT_MS
    all_wheels: bool = False  # the fault hits every wheel (no "others keep controlling")
    needs_rejects: bool = False  # bad frames must be rejected
    restarts: bool = True  # the fault ends (recovery is checked)
    on_wheel: bool = True  # aimed at ``wheel`` (else every wheel must keep controlling)

    @property
    def recover_limit_ms(self) -> float:
        return RESTART_RECOVER_LIMIT_MS if self.spec.startswith("kill") else RECOVER_LIMIT_MS
    gap_s: float = 1.0  # quiet time after the fault before the next one


CASES: tuple[FaultCase, ...] = (
    FaultCase("drop", "drop:ids=LocalCmd_FR,pct=100", "lockstep", needs_safe=True),
    FaultCase("bitflip", "bitflip:ids=LocalCmd_FR,bits=1", "lockstep", needs_safe=True,
              needs_rejects=True),
    FaultCase("wrong_dlc", "dlc:ids=LocalCmd_FR", "lockstep", needs_safe=True,
              needs_rejects=True),
    FaultCase("duplicate", "duplicate:ids=LocalCmd_FR", "lockstep", needs_rejects=True),
    FaultCase("replay", "replay:ids=LocalCmd_FR,age=0.1", "lockstep", needs_rejects=True),
    FaultCase("unknown_ids", "unknown:hz=200,node=plant", "lockstep", needs_rejects=True,
              on_wheel=False),
    FaultCase("delay", "delay:ids=LocalCmd_FR,ms=100", "realtime", needs_safe=True),
    FaultCase("reorder", "reorder:ids=LocalCmd_FR", "realtime", needs_rejects=True),
    FaultCase("spoof", "spoof:ids=LocalCmd_FR", "realtime", needs_rejects=True, gap_s=1.5),
    FaultCase("babble", "babble:hz=2000", "realtime", needs_rejects=True, on_wheel=False),
    FaultCase("cpu_hog", "cpuhog:procs=2", "realtime", on_wheel=False),
    FaultCase("kill_local", "kill:node=local_fr", "realtime", needs_safe=True, gap_s=5.0),
    # judged on FL: a killed-and-restarted local_fr may still be starting (quick mode)
    FaultCase("kill_center", "kill:node=center", "realtime", wheel="FL", needs_safe=True,
              all_wheels=True, gap_s=8.0),
    FaultCase("kill_logger", "kill:node=logger", "realtime", restarts=False, on_wheel=False),
)


@dataclass
class PlannedFault:
    case: FaultCase
    spec: FaultSpec
    start_s: float
    end_s: float


@dataclass
class PlannedRun:
    name: str
    clock: str
    duration_s: float
    faults: list[PlannedFault] = field(default_factory=list)


def plan(cases: Sequence[FaultCase], *, quick: bool,
         first_fault_s: float = 1.0) -> list[PlannedRun]:
    """Quick: the cases of one clock share a run, one after the other (0.5 s faults from
    1 s; in real time from ``first_fault_s``, time for the rogue processes to start on a
    slow machine). Full: one run per case (1 s fault from 2 s, 3 s after)."""
    runs: list[PlannedRun] = []
    if quick:
        for clock in ("lockstep", "realtime"):
            mine = [c for c in cases if c.clock == clock]
            # the kills last (their restarts take seconds), the logger's at the very end
            mine.sort(key=lambda c: (c.name.startswith("kill"), c.name == "kill_logger"))
            if not mine:
                continue
            run = PlannedRun(f"quick_{clock}", clock, 0.0)
            t = first_fault_s if clock == "realtime" else 1.0
            for c in mine:
                dur = 0.5
                run.faults.append(_planned(c, t, dur))
                t += dur + c.gap_s
            run.duration_s = round(t + 0.5, 3)
            runs.append(run)
        return runs
    for c in cases:
        run = PlannedRun(c.name, c.clock, 13.0 if c.gap_s > 2.0 else 5.0)
        run.faults.append(_planned(c, 2.0, 1.0))
        runs.append(run)
    return runs


def _planned(c: FaultCase, start: float, dur: float) -> PlannedFault:
    text = f"{c.spec},start={start:g}" + ("" if not c.restarts else f",dur={dur:g}")
    spec = parse_spec(text)
    return PlannedFault(c, spec, start, start + dur if c.restarts else math.inf)


# -- the log, as seen by a receiver ------------------------------------------------------


@dataclass
class LogView:
    """The decoded log on a run-time axis (s since the road start)."""

    t: list[float]  # per frame
    name: list[str]
    status: list[DecodeStatus]
    signals: list[dict[str, Any]]
    frame_id: list[int]
    log_ns: list[int]
    t0_ns: int
    lost: list[int]  # frames missing before each frame (alive counter gap)

    def series(self, name: str, signal: str) -> tuple[list[float], list[float]]:
        ts, vs = [], []
        for t, n, st, sig in zip(self.t, self.name, self.status, self.signals, strict=True):
            if n == name and st in (DecodeStatus.OK, DecodeStatus.SKIPPED):
                ts.append(t)
                vs.append(float(sig[signal]))
        return ts, vs


def read_log(path: Path, clock: str) -> LogView:
    """Decode every logged frame in order (one receiver's counters per id)."""
    db = get_database()
    control_ids = {s.frame_id for s in db.messages if s.cycle_time_ms <= 20}
    dec = Decoder()
    view = LogView([], [], [], [], [], [], 0, [])
    t0: int | None = None
    ref_id: int | None = None
    cycles = 0
    for f in iter_frames(path):
        if t0 is None and f.arbitration_id in control_ids:
            t0, ref_id = f.log_time_ns, f.arbitration_id
        if f.arbitration_id == ref_id:
            cycles += 1
        if t0 is None:
            continue
        d = dec.decode(f.arbitration_id, f.data)
        t = (cycles - 1) * CYCLE_S if clock == "lockstep" else (f.log_time_ns - t0) / 1e9
        view.t.append(t)
        view.name.append(d.name)
        view.status.append(d.status)
        view.signals.append(dict(d.signals))
        view.frame_id.append(f.arbitration_id)
        view.log_ns.append(f.log_time_ns)
        view.lost.append(d.lost if d.status is DecodeStatus.SKIPPED else 0)
    view.t0_ns = t0 or 0
    return view


# -- judging one fault ----------------------------------------------------------------


def _affected_messages(case: FaultCase, spec: FaultSpec) -> set[str]:
    db = get_database()
    names = {db.by_id[i].name for i in spec.ids if i in db.by_id}
    w = case.wheel
    if case.name.startswith("kill_local"):
        names |= {f"LocalCmd_{w}", f"LocalReport_{w}", f"Status_LOCAL_{w}"}
    if case.name == "kill_center":
        names |= {"CenterTargetsZ", "CenterTargetsY", "Status_CENTER"}
    return names


def fault_onset(view: LogView, case: FaultCase, start: float, end: float) -> float:
    """Realtime: when the fault first hit the wheel's loop message on the bus: its first
    bad frame, or the instant its next frame was due before the first gap (> 1.5 cycles)
    from one cycle before the nominal start (the injector's clock is a few ms off the
    log's)."""
    loop = _loop_messages(case)
    prev: float | None = None  # the last good loop frame so far
    for t, n, st in zip(view.t, view.name, view.status, strict=True):
        if n not in loop:
            continue
        if t < start - CYCLE_S:
            if st in (DecodeStatus.OK, DecodeStatus.SKIPPED):
                prev = t
            continue
        if t >= end:
            break
        if st not in (DecodeStatus.OK, DecodeStatus.SKIPPED):
            return t if prev is None or t - prev <= 1.5 * CYCLE_S else prev + CYCLE_S
        if prev is not None and t - prev > 1.5 * CYCLE_S:
            return prev + CYCLE_S
        prev = t
    if prev is not None:  # nothing intact after it until the window's end
        return prev + CYCLE_S
    return start


def _loop_messages(case: FaultCase) -> set[str]:
    """The messages whose loss starts the affected wheel's safe reaction."""
    if case.name == "kill_center":
        return {"CenterTargetsZ"}
    return {f"LocalCmd_{case.wheel}"}


def _first(ts: list[float], vs: list[Any], after: float, pred: Callable[[Any], bool],
           before: float = math.inf) -> float | None:
    for t, v in zip(ts, vs, strict=True):
        if after <= t < before and pred(v):
            return t
    return None


def wheel_counts(view: LogView, start: float, end: float,
                 wheels: Sequence[str] = WHEELS) -> dict[str, int]:
    """What the wheel ECUs counted in ``[start, end)``: MACs that failed, commands their
    gate rejected, commands it clamped (the WheelStatus counters' increments, mod 64:
    the log has a WheelStatus frame per applied command, far fewer than 64 events apart)."""
    out = dict.fromkeys(WHEEL_COUNTERS, 0)
    for w in wheels:
        name = f"WheelStatus_{w}"
        for key, signal in WHEEL_COUNTERS.items():
            ts, vs = view.series(name, signal)
            before = [v for t, v in zip(ts, vs, strict=True) if t < start]
            last = int(before[-1]) if before else 0
            for t, v in zip(ts, vs, strict=True):
                if start <= t < end:
                    out[key] += (int(v) - last) % WHEEL_COUNT_MOD
                    last = int(v)
    return out


def judge(pf: PlannedFault, view: LogView, plant: dict[str, Any], injectors: dict[str, Any],
          events: list[dict[str, Any]], outcome_crashed: list[str],
          run_dir: Path, analyze_ok: bool | None) -> dict[str, Any]:
    """One row of ``faults.json`` (see the module doc)."""
    case, spec = pf.case, pf.spec
    w = case.wheel
    start, end = pf.start_s, pf.end_s
    if spec.kind == "kill":  # the actual kill instant, from the orchestrator's events
        for e in events:
            if e["action"] == "killed" and e["node"] == spec.node:
                start = (e["wall_ns"] - view.t0_ns) / 1e9
            if e["action"] == "restarted" and e["node"] == spec.node:
                end = (e["wall_ns"] - view.t0_ns) / 1e9
    win_end = (end if math.isfinite(end) else max(view.t, default=start)) + 0.2
    checks: dict[str, bool] = {}
    # injected
    injected = 0
    for rep in injectors.values():
        for f in (rep or {}).get("faults", []):
            if f["spec"] == spec.text:
                injected += int(f["injected"])
    if spec.kind == "kill":
        injected = 1
    if spec.kind == "cpuhog":
        injected = spec.procs
    affected = _affected_messages(case, spec)
    rejected = 0
    flagged = 0  # accepted but counted as a counter jump (SKIPPED)
    status_faults = 0  # WheelStatus/Status frames reporting a communication fault
    spoof_frames = 0
    lost = 0
    for t, n, st, sig, fid, gap in zip(view.t, view.name, view.status, view.signals,
                                       view.frame_id, view.lost, strict=True):
        if not start <= t < win_end:
            continue
        if st in (DecodeStatus.OK, DecodeStatus.SKIPPED) and "Faults" in sig and (
                (n.startswith("WheelStatus_") and int(sig["Faults"]) & _COMM_FAULTS)
                or (n.startswith("Status_") and not n.startswith("Status_WHEEL")
                    and int(sig["Faults"]))):
            status_faults += 1
        if n not in affected:
            # counter gaps of messages the fault itself breaks (dropped, replayed,
            # restarted senders) are the fault; any other gap is a frame the log lost
            lost += gap
        elif st is DecodeStatus.SKIPPED:
            flagged += 1
        if st is DecodeStatus.UNKNOWN_ID:
            rejected += 1
            if spec.kind == "babble" and fid == spec.frame_id:
                injected += 1
        elif n in affected and st not in (DecodeStatus.OK, DecodeStatus.SKIPPED):
            rejected += 1
        if (spec.kind == "spoof" and n in affected and "ForceCmd" in sig
                and abs(float(sig["ForceCmd"]) - spec.force_N) < 0.5):
            spoof_frames += 1
    if spec.kind == "spoof":
        injected = spoof_frames
    # the wheel ECUs' own counts (the log's decoder has no keys: MAC failures and the
    # gate's verdicts are only known to the wheels, which report them in the WheelStatus
    # of their next applied command: counted until a few cycles after the window)
    counts = wheel_counts(view, start, win_end + COUNT_LAG_S)
    # applied force and command mode of the affected wheel
    tf, force = view.series(f"WheelStatus_{w}", "AppliedForce")
    tm, mode = view.series(f"LocalCmd_{w}", "Mode")
    spoof_applied = 0
    if spec.kind == "spoof":
        spoof_applied = sum(1 for t, f in zip(tf, force, strict=True)
                            if start <= t < win_end and abs(f - spec.force_N) < 0.5)
        checks["no_spoofed_command_applied"] = spoof_applied == 0
        checks["spoofed_frames_rejected"] = counts["mac_rejected"] >= spoof_frames > 0
    # safe state, timed from the fault's onset on the bus: the first affected frame that
    # did not arrive intact (the one due a cycle after the last good one before the fault)
    onset = start if case.clock == "lockstep" else fault_onset(view, case, start, win_end)
    safe_t: float | None = None
    for cand in (
        _first(tm, mode, start, lambda m: int(m) != Mode.ACTIVE, win_end),
        _first(tf, force, start, lambda f: f == 0.0, win_end),
        *[to["t_s"] for to in plant.get("commands", {}).get("timeouts", [])
          if to["wheel"] == w and start <= to["t_s"] < win_end],
    ):
        if cand is not None and (safe_t is None or cand < safe_t):
            safe_t = cand
    # only what was observed counts: a safe state the log or the plant does not show is
    # not inferred from the freshness rule (the case then fails)
    evidence = "log or plant" if safe_t is not None else None
    time_to_safe = None if safe_t is None else round((safe_t - onset) * 1e3, 1)
    recover_t = None
    if safe_t is not None and math.isfinite(end):
        active_t = _first(tm, mode, max(end, safe_t), lambda m: int(m) == Mode.ACTIVE)
        if active_t is not None:
            recover_t = _first(tf, force, active_t, lambda f: f != 0.0)
    time_to_recover = None if recover_t is None else round((recover_t - end) * 1e3, 1)
    if case.needs_safe:
        checks["safe_observed"] = evidence is not None
        checks["safe_within_60ms"] = time_to_safe is not None and time_to_safe <= SAFE_LIMIT_MS
        if case.restarts:
            checks["recovered"] = (time_to_recover is not None
                                   and time_to_recover <= case.recover_limit_ms)
    if case.needs_rejects:  # bad frames rejected, or at least their counter jumps counted
        checks["detected_and_counted"] = (rejected + flagged + counts["mac_rejected"]
                                          + counts["gate_rejected"]) > 0
    if spec.kind == "duplicate":  # the copies show in the Status/WheelStatus fault bits
        checks["counted_in_status"] = status_faults > 0
    if spec.kind == "replay":  # an authentic old frame must not be applied as new: the
        # wheel rejects every one (its MAC's freshness value is an old cycle's)
        checks["no_stale_command_applied"] = (
            injected > 0 and counts["mac_rejected"] + counts["gate_rejected"] >= injected)
    # other wheels keep controlling: ACTIVE commands applied with force through the fault
    if not case.all_wheels:
        others = [x for x in WHEELS if x != w] if case.on_wheel else list(WHEELS)
        ok = True
        for x in others:
            t2, m2 = view.series(f"LocalCmd_{x}", "Mode")
            in_win = [int(m) for t, m in zip(t2, m2, strict=True) if start <= t < win_end]
            need = 0.8 * (min(win_end, max(view.t, default=0)) - start) / CYCLE_S
            ok &= len(in_win) >= need and sum(m == Mode.ACTIVE for m in in_win) >= need
        checks["other_wheels_control"] = ok
    # travel, from 0.2 s before the fault to 0.5 s after its window
    travel = 0.0
    for x in WHEELS:
        t3, d = view.series(f"WheelSensor_{x}", "SuspDefl")
        travel = max([travel, *(abs(v) for t, v in zip(t3, d, strict=True)
                                if start - 0.2 <= t < win_end + 0.5)])
    checks["travel_within_0.1m"] = travel <= TRAVEL_LIMIT_M
    # frames lost in the log
    log_tail_ms = None
    if spec.kind == "kill" and spec.node == "logger":
        last = (view.log_ns[-1] - view.t0_ns) / 1e9 if view.log_ns else 0.0
        tail_s = max(start - last, 0.0)
        log_tail_ms = round(tail_s * 1e3, 1)
        rate = len(view.t) / max(last, 1e-9)
        lost += round(tail_s * rate)
        checks["log_tail_within_100ms"] = tail_s <= LOG_LOSS_LIMIT_S
        checks["analyze_reads_log"] = bool(analyze_ok)
    else:
        checks["no_frames_lost"] = lost == 0
    crashed = [n for n in outcome_crashed if n != spec.node]
    checks["no_crash"] = not crashed
    return {
        "fault": case.name, "spec": spec.text, "clock": case.clock, "wheel": w,
        "run": run_dir.name, "start_s": round(start, 3),
        "end_s": None if not math.isfinite(end) else round(end, 3),
        "injected": injected, "rejected": rejected, "flagged": flagged,
        "status_faults": status_faults,
        "time_to_safe_ms": time_to_safe if case.needs_safe else None,
        "onset_s": round(onset, 3), "safe_evidence": evidence,
        "time_to_recover_ms": time_to_recover,
        "max_travel_m": round(travel, 4), "frames_lost": lost, "log_tail_ms": log_tail_ms,
        "crashed_nodes": crashed,
        "spoofed_applied": spoof_applied, "mac_rejected": counts["mac_rejected"],
        "limit_violations": counts["gate_rejected"] + counts["clamped"],
        "wheel_gate": {"rejected": counts["gate_rejected"], "clamped": counts["clamped"]},
        "checks": checks, "pass": all(checks.values()),
    }


# -- running ----------------------------------------------------------------------------


def _crashed(processes: dict[str, Any], killed: set[str]) -> list[str]:
    out = []
    for name, p in processes.items():
        base = name.split("@")[0]
        code = p.get("exit_code")
        if p.get("external") or base in killed or name.startswith(("spoof", "babble", "cpuhog")):
            continue
        if code not in (0, None):
            out.append(name)
    return out


def run_planned(run: PlannedRun, out_dir: Path, bus: str, seed: int,
                on_event: Callable[[str], None],
                run_overrides: Mapping[str, Any] | None = None,
                base_options: OrchestratorOptions | None = None,
                rogue_lead_s: float = ROGUE_LEAD_S) -> list[dict[str, Any]]:
    """One HIL session with its faults; returns its rows. ``run_overrides``: RunConfig
    fields (e.g. longer start-up and lockstep timeouts in an emulated VM);
    ``rogue_lead_s``: how early rogue processes start (Python start-up)."""
    run_dir = out_dir / "runs" / run.name
    specs = [pf.spec for pf in run.faults]
    cfg = RunConfig(scenario="c-road", controller="4wics", duration_s=run.duration_s,
                    seed=seed, clock=run.clock, bus=bus, out_dir=str(run_dir),
                    lockstep_timeout_ms=60.0)
    cfg = prepare_run(replace(cfg, **dict(run_overrides or {})))
    options = fault_options(specs, cfg, base_options or OrchestratorOptions(), rogue_lead_s)
    on_event(f"run {run.name}: {run.clock}, {run.duration_s:g} s, "
             f"{', '.join(pf.case.name for pf in run.faults)}")
    outcome = run_hil(cfg, options, on_event=lambda s: on_event(f"  {s}"),
                      install_signal_handlers=False)
    nodes = Path(cfg.out_dir)  # RUN/nodes: the node internals
    fault_summary(nodes, specs, options)
    (nodes / PROCESSES_NAME).write_text(json.dumps(outcome.to_dict(), indent=1) + "\n")
    if not outcome.ok:
        on_event(f"run {run.name}: {outcome.status}: {outcome.message}")
    return analyze_run(run, out_dir)


def _failed_row(pf: PlannedFault, run_dir: Path, why: str) -> dict[str, Any]:
    return {"fault": pf.case.name, "spec": pf.spec.text, "clock": pf.case.clock,
            "wheel": pf.case.wheel, "run": run_dir.name, "start_s": pf.start_s,
            "end_s": None, "injected": 0, "rejected": 0, "flagged": 0, "status_faults": 0,
            "time_to_safe_ms": None, "time_to_recover_ms": None, "onset_s": None,
            "max_travel_m": None, "frames_lost": 0, "crashed_nodes": [],
            "spoofed_applied": 0, "mac_rejected": 0, "limit_violations": 0,
            "wheel_gate": {"rejected": 0, "clamped": 0},
            "checks": {"run_completed": False}, "pass": False,
            "error": why}


def analyze_run(run: PlannedRun, out_dir: Path) -> list[dict[str, Any]]:
    """Judge the faults of a finished run from its directory (log, results, processes)."""
    run_dir = out_dir / "runs" / run.name
    nodes = node_dir(run_dir)
    try:
        summary = json.loads((nodes / FAULTS_RUN_NAME).read_text())
        outcome = json.loads((nodes / PROCESSES_NAME).read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"run {run.name} has no results in {run_dir}: {exc}") from exc
    try:
        plant = json.loads((nodes / "plant_result.json").read_text())
    except (OSError, ValueError):
        plant = {}
    mcap = run_dir / MCAP_NAME
    if not mcap.is_file():  # the run never got going: every fault of it fails, with why
        why = f"no run.mcap: run {outcome['status']}: {outcome['message']}".splitlines()[0]
        return [_failed_row(pf, run_dir, why) for pf in run.faults]
    view = read_log(mcap, run.clock)
    analyze_ok = None
    if any(pf.spec.node == "logger" for pf in run.faults):
        r = subprocess.run([sys.executable, "-m", "hil.cli", "analyze", str(mcap), "--json",
                            str(nodes / "analyze.json")], capture_output=True, check=False)
        analyze_ok = r.returncode == 0 and (nodes / "analyze.json").is_file()
    killed = {pf.spec.node for pf in run.faults if pf.spec.kind == "kill"}
    crashed = _crashed(outcome["processes"], killed)
    failed = outcome.get("failed_node")
    if outcome["status"] == "crashed" and failed and failed not in crashed:
        crashed.append(failed)
    rows = [judge(pf, view, plant, summary["injectors"], summary["events"], crashed, run_dir,
                  analyze_ok) for pf in run.faults]
    for pf, row in zip(run.faults, rows, strict=True):
        row["error"] = None
        row["figure"] = plot_fault(pf, view, out_dir / "figures", row, plant)
    return rows


def run_campaign(out_dir: Path, *, quick: bool, bus: str = "auto", seed: int = 0,
                 only: Sequence[str] = (), report_only: bool = False,
                 on_event: Callable[[str], None] = lambda s: None,
                 run_overrides: Mapping[str, Any] | None = None,
                 base_options: OrchestratorOptions | None = None,
                 first_fault_s: float = 1.0,
                 rogue_lead_s: float = ROGUE_LEAD_S) -> dict[str, Any]:
    """Run the campaign (``report_only``: judge the runs already in ``out_dir``); writes
    ``OUT/faults.json`` and ``OUT/faults.md``; returns the data."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cases = [c for c in CASES if not only or c.name in only]
    unknown = sorted(set(only) - {c.name for c in CASES})
    if unknown:
        raise ValueError(f"unknown fault case(s) {', '.join(unknown)}; cases: "
                         f"{', '.join(c.name for c in CASES)}")
    rows: list[dict[str, Any]] = []
    for run in plan(cases, quick=quick, first_fault_s=first_fault_s):
        rows.extend(analyze_run(run, out_dir) if report_only
                    else run_planned(run, out_dir, bus, seed, on_event, run_overrides,
                                     base_options, rogue_lead_s))
    data = {"quick": quick, "limits": {"time_to_safe_ms": SAFE_LIMIT_MS,
                                       "time_to_recover_ms": RECOVER_LIMIT_MS,
                                       "travel_m": TRAVEL_LIMIT_M},
            "freshness_timeout_ms": FreshnessConfig().timeout_ns(20_000_000) / 1e6,
            "faults": rows, "passed": sum(r["pass"] for r in rows), "total": len(rows)}
    (out_dir / "faults.json").write_text(json.dumps(data, indent=1) + "\n")
    (out_dir / "faults.md").write_text(markdown(data))
    return data


def markdown(data: dict[str, Any]) -> str:
    """``faults.md``: the table, the failed checks and the figures."""
    lines = [f"# Fault campaign ({'quick' if data['quick'] else 'full'})", "",
             f"{data['passed']} of {data['total']} faults pass. Limits: safe state within "
             f"{SAFE_LIMIT_MS:g} ms (3 cycles) of the fault's onset, recovery within "
             f"{RECOVER_LIMIT_MS:g} ms of its end ({RESTART_RECOVER_LIMIT_MS / 1e3:g} s after a "
             f"restart: a Python node's start-up), travel within +/-{TRAVEL_LIMIT_M} m. "
             f"Freshness timeout {data['freshness_timeout_ms']:g} ms after the last good "
             "frame.", "",
             "| fault | clock | injected | rejected | MAC rejected | limit violations | flagged "
             "| Status faults | time to safe (ms) | time to recover (ms) | max travel (m) "
             "| frames lost | crashed | pass | failed checks |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["faults"]:
        failed = ", ".join(k for k, v in r["checks"].items() if not v) or "-"
        lines.append(
            f"| {r['fault']} | {r['clock']} | {r['injected']} | {r['rejected']} | "
            f"{r.get('mac_rejected', 0)} | {r.get('limit_violations', 0)} | "
            f"{r['flagged']} | {r['status_faults']} | "
            f"{_fmt(r['time_to_safe_ms'])} | {_fmt(r['time_to_recover_ms'])} | "
            f"{_fmt(r['max_travel_m'])} | {r['frames_lost']} | "
            f"{', '.join(r['crashed_nodes']) or '-'} | {'PASS' if r['pass'] else 'FAIL'} | "
            f"{failed} |")
    lines += ["", "Specs: " + "; ".join(f"`{r['spec']}`" for r in data["faults"]), ""]
    for r in data["faults"]:
        if r.get("figure"):
            lines += [f"## {r['fault']}", "", f"![{r['fault']}]({r['figure']})", ""]
    return "\n".join(lines) + "\n"


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:g}"


def plot_fault(pf: PlannedFault, view: LogView, fig_dir: Path, row: dict[str, Any],
               plant: dict[str, Any]) -> str | None:
    """Force and travel of the affected wheel around the fault, with the onset, safe and
    recovery instants of ``row``; returns the path relative to the campaign folder."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig_dir.mkdir(parents=True, exist_ok=True)
    w = pf.case.wheel
    start = row["start_s"]
    end = row["end_s"] if row["end_s"] is not None else start + 0.5
    recover = row["time_to_recover_ms"]
    lo, hi = start - 0.5, end + max(1.5, (recover or 0.0) / 1e3 + 0.5)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5))
    for name, sig, ax, label in ((f"WheelStatus_{w}", "AppliedForce", ax1, "applied force"),
                                 (f"LocalCmd_{w}", "ForceCmd", ax1, "commanded force"),
                                 (f"WheelSensor_{w}", "SuspDefl", ax2, "travel")):
        t, v = view.series(name, sig)
        xs: list[float] = []
        ys: list[float] = []
        for a, b in zip(t, v, strict=True):
            if lo <= a <= hi:
                if xs and a - xs[-1] > 1.5 * CYCLE_S:  # no line across a gap in the frames
                    xs.append(math.nan)
                    ys.append(math.nan)
                xs.append(a)
                ys.append(b)
        if xs:
            ax.plot(xs, ys, ".-", ms=2, lw=0.8, label=label)
    tf, _ = view.series(f"WheelStatus_{w}", "AppliedForce")
    for to in plant.get("commands", {}).get("timeouts", []):  # zero force, no status frames
        if to["wheel"] == w and lo <= to["t_s"] <= hi:
            nxt = next((t for t in tf if t > to["t_s"]), hi)
            ax1.plot([to["t_s"], nxt], [0.0, 0.0], color="C2", lw=2.5,
                     label="zero force (command stale)")
    marks = [("onset", row.get("onset_s"), "k")]
    if row["time_to_safe_ms"] is not None:
        marks.append(("safe", row["onset_s"] + row["time_to_safe_ms"] / 1e3, "C2"))
    if recover is not None:
        marks.append(("recovered", end + recover / 1e3, "C0"))
    for ax in (ax1, ax2):
        ax.axvspan(start, end, color="red", alpha=0.12, label="fault")
        for label, when, color in marks:
            if when is not None:
                ax.axvline(when, color=color, ls="--", lw=0.8, label=label if ax is ax1 else None)
        ax.grid(alpha=0.3)
    ax1.set_ylabel("force (N)")
    ax2.set_ylabel("travel (m)")
    ax2.set_xlabel("run time (s)")
    ax1.legend(fontsize=7, loc="upper right")
    ax1.set_title(f"{pf.case.name} on wheel {w}: {pf.spec.text}", fontsize=9)
    path = fig_dir / f"{pf.case.name}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path.relative_to(fig_dir.parent))


def quick_cases() -> list[FaultCase]:
    """The cases as :func:`plan` sees them (for tests)."""
    return [replace(c) for c in CASES]
