"""Logical execution time in a run: its misses, its frames by cycle, and what the misses explain.

A real-time run on LET computes what the offline runner computes from the same frames:
every ECU steps cycle ``k``'s inputs at ``t_k`` and every command acts at ``t_k +
D_apply``. It can only differ where a frame missed its instant (a counted miss: the
receiver's fallback ran instead). So the report compares the commands and targets of
the log, cycle by cycle, with the offline run (:func:`compare_frames`), and with the
offline run re-simulated with exactly the run's misses (``SimConfig.misses``): that
one must be equal everywhere.

Misses are recorded by the nodes themselves (``NODE.stats.json`` ``let``, the plant's
wheel ECUs in ``plant_result.json`` ``let``), with the frame's cycle and lateness (ms
after the give-up instant; None: it never came).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from firmware_py.comm import codec
from firmware_py.comm.let import LetTable
from fourwics_contract import CYCLE_MOD, WHEELS
from hil.analysis.timing import extract_raw
from hil.mcap_log import FrameArrays

# what the determinism check compares: the targets and every command
COMPARED_MESSAGES = ("CenterTargetsZ", "CenterTargetsY", *(f"LocalCmd_{w}" for w in WHEELS),
                     *(f"CentralCmd_{w}" for w in WHEELS))
CYCLE_SIGNAL = "CycleIndex"


@dataclass
class OfflineTwin:
    """The offline run of a HIL run's configuration (with or without its misses): its
    50 Hz body samples (at each ``t_k``), its plant-rate metrics and its frames of
    :data:`COMPARED_MESSAGES` by cycle."""

    body: dict[str, np.ndarray]
    plant_rate: dict[str, Any]
    frames: dict[str, dict[int, bytes]] = field(default_factory=dict)
    misses: tuple[tuple[str, int, str], ...] = ()


def frame_cycles(index: np.ndarray, times_ns: np.ndarray, period_ns: int | None,
                 t0_ns: int | None = None) -> np.ndarray:
    """The control cycle of each frame of one message (in send order) from its
    CycleIndex. With the instant of cycle 0 (``t0_ns``, real time): the latest cycle with
    the index at or before the cycle its log time falls in, rounded to the nearest
    instant (a frame is never sent before its cycle; up to 15 periods late). Without it
    the first frame's cycle is its index (a run's first cycles), each next one the cycle
    with its index nearest to the previous cycle plus the periods elapsed (``period_ns``
    None, lockstep: the next cycle with its index)."""
    out = np.zeros(index.size, dtype=np.int64)
    half = CYCLE_MOD // 2
    prev = -1
    for i in range(index.size):
        ci = int(index[i])
        if period_ns is not None and t0_ns is not None:
            ref = (int(times_ns[i]) - t0_ns + period_ns // 2) // period_ns
            k = ref - (ref - ci) % CYCLE_MOD
        elif prev < 0:
            k = ci
        elif period_ns is None:
            k = prev + (ci - prev - 1) % CYCLE_MOD + 1
        else:
            ref = prev + int(round((int(times_ns[i]) - int(times_ns[i - 1])) / period_ns))
            k = ref + (ci - ref + half) % CYCLE_MOD - half
        out[i] = k
        prev = k
    return out


def cycle_zero_ns(fa: FrameArrays, period_ns: int) -> int | None:
    """The log time of cycle 0's instant: the plant's first ``BodyPreview`` frame (sent at
    its cycle's instant, in the run's first cycles) less its cycle index's periods."""
    spec = codec.get_database().spec("BodyPreview")
    rows = np.flatnonzero((fa.arbitration_id == spec.frame_id) & ~fa.is_extended
                          & ~fa.is_error_frame & (fa.length == spec.dlc))
    if rows.size == 0:
        return None
    first = rows[np.argmin(fa.log_time_ns[rows])]
    index = extract_raw(fa.data[first:first + 1], spec.message.get_signal_by_name(CYCLE_SIGNAL))
    return int(fa.log_time_ns[first]) - int(index[0]) * period_ns


def frames_by_cycle(fa: FrameArrays, messages: Iterable[str] = COMPARED_MESSAGES,
                    period_ns: int | None = None, t0_ns: int | None = None
                    ) -> dict[str, dict[int, bytes]]:
    """``{message: {cycle: data}}`` of the logged frames of ``messages`` (cycles by
    :func:`frame_cycles`, real time from cycle 0's instant: ``t0_ns``, the plant's own
    (``plant_result.json`` ``t0_epoch_ns``) where known, else :func:`cycle_zero_ns`, which
    a first BodyPreview sent more than half a period late puts whole index turns off;
    ``period_ns`` None for a lockstep log). A repeated cycle keeps its first frame."""
    db = codec.get_database()
    if period_ns is None:
        t0_ns = None
    elif t0_ns is None:
        t0_ns = cycle_zero_ns(fa, period_ns)
    out: dict[str, dict[int, bytes]] = {}
    for name in messages:
        got = _frames_and_cycles(fa, name, period_ns, t0_ns)
        if got is None:
            continue
        rows, cycles = got
        dlc = db.spec(name).dlc
        by: dict[int, bytes] = {}
        for k, row in zip(cycles.tolist(), fa.data[rows], strict=True):
            by.setdefault(k, bytes(row[:dlc]))
        out[name] = by
    return out


def _frames_and_cycles(fa: FrameArrays, name: str, period_ns: int | None, t0_ns: int | None
                       ) -> tuple[np.ndarray, np.ndarray] | None:
    """The rows of message ``name``'s well-formed frames by log time and each one's cycle
    (:func:`frame_cycles`); None when the log holds none."""
    spec = codec.get_database().spec(name)
    rows = np.flatnonzero((fa.arbitration_id == spec.frame_id) & ~fa.is_extended
                          & ~fa.is_error_frame & (fa.length == spec.dlc))
    if rows.size == 0:
        return None
    rows = rows[np.argsort(fa.log_time_ns[rows], kind="stable")]
    index = extract_raw(fa.data[rows], spec.message.get_signal_by_name(CYCLE_SIGNAL))
    return rows, frame_cycles(index, fa.log_time_ns[rows], period_ns, t0_ns)


def compare_frames(run: Mapping[str, Mapping[int, bytes]],
                   ref: Mapping[str, Mapping[int, bytes]],
                   cycles: int | None = None) -> dict[str, Any]:
    """Cycle-by-cycle byte comparison over the cycles both have: per message the frames
    compared, equal, and the first differing cycle; in all, the cycles with any
    difference (``differing_cycles``) and the first one.

    With ``cycles`` (the run's cycle count) the complete cycles (all but the last, which
    the run's end may cut) are checked for frames on one side only (``one_sided``: then
    the result is not ``identical``) and for cycles where neither side has the message
    (``absent_both``: a sender that sent nothing there, in the run and in the reference);
    ``compared + absent_both`` is then ``messages x (cycles - 1)``."""
    per: dict[str, Any] = {}
    differing: set[int] = set()
    compared = equal = one_sided = absent_both = 0
    names = sorted(set(run) | set(ref))
    for name in names:
        a, b = run.get(name, {}), ref.get(name, {})
        common = sorted(set(a) & set(b))
        diff = [k for k in common if a[k] != b[k]]
        differing.update(diff)
        only_run = len(set(a) - set(b))
        only_ref = len(set(b) - set(a))
        per[name] = {"compared": len(common), "equal": len(common) - len(diff),
                     "first_difference": diff[0] if diff else None,
                     "only_in_run": only_run, "only_in_offline": only_ref}
        if cycles is not None:
            complete = set(range(max(cycles - 1, 0)))
            sided = len((set(a) ^ set(b)) & complete)
            neither = len(complete - set(a) - set(b))
            per[name]["one_sided_complete_cycles"] = sided
            per[name]["absent_both_complete_cycles"] = neither
            one_sided += sided
            absent_both += neither
        compared += len(common)
        equal += len(common) - len(diff)
    out = {"compared": compared, "equal": equal,
           "identical": compared > 0 and compared == equal,
           "differing_cycles": len(differing),
           "first_differing_cycle": min(differing) if differing else None,
           "messages": per}
    if cycles is not None:
        out["one_sided"] = one_sided
        out["absent_both"] = absent_both
        out["identical"] = out["identical"] and one_sided == 0
    return out


def collect_misses(node_stats: Mapping[str, Mapping[str, Any] | None],
                   plant_result: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """Every LET miss of a run: ``{"node" (DBC node), "cycle", "frame", "lateness_ms"}``
    from the controller nodes' stats and the plant's wheel ECUs, by cycle."""
    out: list[dict[str, Any]] = []
    sources = [*(s.get("let") if s else None for s in node_stats.values()),
               *((plant_result or {}).get("let") or {}).get("wheels", {}).values()]
    for let in sources:
        if not let:
            continue
        for m in let.get("misses", []):
            out.append({"node": let.get("node"), **m})
    out.sort(key=lambda m: (m["cycle"], str(m["node"]), m["frame"]))
    return out


def miss_keys(misses: Iterable[Mapping[str, Any]]) -> tuple[tuple[str, int, str], ...]:
    """The ``(receiver DBC node, cycle, message)`` of each miss (``SimConfig.misses``)."""
    return tuple(sorted({(str(m["node"]), int(m["cycle"]), str(m["frame"])) for m in misses}))


def arrivals_by_cycle(fa: FrameArrays, messages: Iterable[str], period_ns: int,
                      t0_ns: int) -> dict[str, dict[int, int]]:
    """``{message: {cycle: ns}}`` (real time): the log time of each cycle's first frame
    of ``messages`` after that cycle's instant (cycles as in :func:`arrival_offsets_ns`)."""
    out: dict[str, dict[int, int]] = {}
    for name in messages:
        got = _frames_and_cycles(fa, name, period_ns, t0_ns)
        by: dict[int, int] = {}
        if got is not None:
            rows, cycles = got
            for k, t in zip(cycles.tolist(), fa.log_time_ns[rows].tolist(), strict=True):
                by.setdefault(k, t - (t0_ns + k * period_ns))
        out[name] = by
    return out


def arrival_offsets_ns(fa: FrameArrays, messages: Iterable[str], period_ns: int,
                       t0_ns: int) -> dict[str, np.ndarray]:
    """Each logged frame of ``messages`` (real time): its log time after its own cycle's
    instant (ns; cycles by :func:`frame_cycles` from cycle 0's instant ``t0_ns``)."""
    out: dict[str, np.ndarray] = {}
    for name in messages:
        got = _frames_and_cycles(fa, name, period_ns, t0_ns)
        if got is not None:
            rows, cycles = got
            out[name] = fa.log_time_ns[rows].astype(np.int64) - (t0_ns + cycles * period_ns)
    return out


def smallest_apply_delay_ns(latest_ns: Mapping[str, int], period_ns: int, schedule: str,
                            tick_ns: int = 1_000_000) -> int | None:
    """The smallest D_apply (a whole number of ``tick_ns``, at most the period) whose LET
    windows every frame of a run fell in: each message's latest arrival after its
    cycle's instant (``latest_ns``, ns) before its earliest same-cycle give-up instant at
    that D_apply (:class:`firmware_py.comm.let.LetTable`). The ECUs compute as soon as a
    cycle's inputs are there, so a run without misses sends the same frames at the same
    times under any D_apply whose windows hold them. None: not even one period."""
    for d in range(tick_ns, period_ns + 1, tick_ns):
        table = LetTable(period_ns, d, schedule)
        try:
            table.check()
        except ValueError:
            continue
        if all(t < table.window_end[m] for m, t in latest_ns.items() if m in table.window_end):
            return d
    return None
