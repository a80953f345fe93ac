"""The schedule of a control period: the LET windows of :mod:`firmware_py.comm.let` as slots.

Each control-rate message gets a slot ``[start_ms, end_ms)`` after the control instant
``t_k``: from its release (time-triggered messages at their ``GenMsgStartDelayTime``:
the body ECU at 0 ms, the wheel sensors at +1 ms; computed messages with the latest of
the inputs their ``SlotTrigger`` names) to its give-up instant at its receivers (the
commands at ``D_apply``, the inputs of a node one hop before its outputs are due,
reports and status at the end of the period). A frame outside its slot is a miss of
logical execution time: its receiver gave it up, or it was sent before its inputs
could exist.

The plant sends the time-triggered frames at their release (``--schedule
time-triggered``, the default; ``burst`` sends them all at the control instant, kept
for the A/B), and :func:`hil.analysis.slots.slot_report` checks every logged frame
against its slot. Messages at other rates (``Status_*`` heartbeats) have no slot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from firmware_py.calibration import DEFAULT_APPLY_DELAY_S
from firmware_py.comm import codec
from firmware_py.comm.codec import CanDatabase
from firmware_py.comm.let import HOP_NS, SCHEDULES, LetTable
from firmware_py.comm.let import control_period_ns as _period_ns

HOP_BUDGET_MS = HOP_NS / 1e6  # one hop's share of the period (the chains' p99 target)
DEFAULT_APPLY_DELAY_NS = round(DEFAULT_APPLY_DELAY_S * 1e9)
__all__ = ["HOP_BUDGET_MS", "SCHEDULES", "Slot", "control_period_ms", "schedule_table",
           "send_offsets_ns"]


@dataclass(frozen=True)
class Slot:
    """One message's slot: sent in ``[start_ms, end_ms)`` after the control instant;
    ``trigger``: the same-cycle inputs it is computed from (() for a time-triggered one)."""

    message: str
    start_ms: float
    end_ms: float
    trigger: tuple[str, ...] = ()

    @property
    def timed(self) -> bool:
        return not self.trigger

    def as_dict(self) -> dict[str, Any]:
        return {"start_ms": self.start_ms, "end_ms": self.end_ms,
                "trigger": "time" if self.timed else " and ".join(self.trigger)}


def control_period_ms(db: CanDatabase | None = None) -> int:
    """The control period: the shortest cycle time of the DBC (20 ms)."""
    return _period_ns(db) // 1_000_000


def schedule_table(db: CanDatabase | None = None, *, apply_delay_ns: int | None = None,
                   schedule: str = "time-triggered") -> dict[str, Slot]:
    """Every control-rate message's slot: its LET window for ``apply_delay_ns``
    (default: the shipped calibrations' D_apply) under ``schedule`` (see module doc).

    Raises ValueError for a trigger that is not a control-rate message or a trigger
    cycle.
    """
    database = db or codec.get_database()
    let = LetTable(_period_ns(database),
                   DEFAULT_APPLY_DELAY_NS if apply_delay_ns is None else apply_delay_ns,
                   schedule, database)
    out: dict[str, Slot] = {}
    for name in let.messages():
        start, end = let.window_ns(name)
        out[name] = Slot(name, start / 1e6, end / 1e6, let.triggers[name])
    return out


def send_offsets_ns(messages: list[str], schedule: str,
                    table: dict[str, Slot] | None = None) -> dict[str, int]:
    """When (ns after the control instant) the plant sends each of its ``messages``:
    the slot start under ``time-triggered``, 0 under ``burst``."""
    if schedule not in SCHEDULES:
        raise ValueError(f"unknown schedule {schedule!r}; choose from {', '.join(SCHEDULES)}")
    if schedule == "burst":
        return dict.fromkeys(messages, 0)
    slots = table if table is not None else schedule_table()
    return {m: round(slots[m].start_ms * 1e6) if m in slots else 0 for m in messages}
