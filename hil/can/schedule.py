"""The time-triggered schedule of a control period, derived from the DBC.

Each control-rate message gets a slot ``[start_ms, end_ms)`` inside the period (ms
after slot 0 of cycle ``k``: when the body ECU's frame goes out, right after the plant
integrated up to the control instant ``k T``):

* **time-triggered** messages (no ``SlotTrigger`` attribute) are sent at their
  ``GenMsgStartDelayTime`` (the DBC's standard start-offset attribute): the body ECU at
  0 ms, the wheel sensors at +2 ms; their slot is ``HOP_BUDGET_MS`` wide;
* **on-arrival** messages (``SlotTrigger "MSG [MSG...]"``: sent when one of those
  arrives) start with their trigger's slot and end ``HOP_BUDGET_MS`` after it (one hop,
  the chains' 1 ms target): the center's targets in [0, 2) ms, before the wheel sensors
  reach the locals; the locals' commands in [2, 4); the wheels' status in [2, 5).

So the nodes do not all wake at once: the center runs alone in the first slot, the
locals and wheels in the next ones. The plant sends the time-triggered frames at their
offsets (``--schedule time-triggered``, the default; ``burst`` sends them all at the
control instant, the old behaviour, kept for the A/B), and
:func:`hil.analysis.slots.slot_misses` checks every logged frame against its slot.
Messages at other rates (``Status_*`` heartbeats) have no slot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from firmware_py.comm import codec
from firmware_py.comm.codec import CanDatabase

START_ATTRIBUTE = "GenMsgStartDelayTime"
TRIGGER_ATTRIBUTE = "SlotTrigger"
HOP_BUDGET_MS = 1.0  # one hop's share of the period (the chains' p99 target)
SCHEDULES = ("time-triggered", "burst")


@dataclass(frozen=True)
class Slot:
    """One message's slot: sent in ``[start_ms, end_ms)`` after the control instant;
    ``trigger``: the messages whose arrival sends it (() for a time-triggered one)."""

    message: str
    start_ms: float
    end_ms: float
    trigger: tuple[str, ...] = ()

    @property
    def timed(self) -> bool:
        return not self.trigger

    def as_dict(self) -> dict[str, Any]:
        return {"start_ms": self.start_ms, "end_ms": self.end_ms,
                "trigger": "time" if self.timed else " or ".join(self.trigger)}


def _attr(spec: codec.MessageSpec, name: str) -> Any:
    attrs = spec.message.dbc.attributes if spec.message.dbc is not None else {}
    a = attrs.get(name)
    return None if a is None else a.value


def control_period_ms(db: CanDatabase | None = None) -> int:
    """The control period: the shortest cycle time of the DBC (20 ms)."""
    database = db or codec.get_database()
    return min(s.cycle_time_ms for s in database.messages if s.cycle_time_ms > 0)


def schedule_table(db: CanDatabase | None = None) -> dict[str, Slot]:
    """Every control-rate message's slot, from the DBC attributes (see module doc).

    Raises ValueError for a trigger that is not a control-rate message, a trigger cycle,
    or a slot that ends after the period.
    """
    database = db or codec.get_database()
    period = control_period_ms(database)
    specs = {s.name: s for s in database.messages if s.cycle_time_ms == period}
    triggers: dict[str, tuple[str, ...]] = {}
    for name, spec in specs.items():
        text = _attr(spec, TRIGGER_ATTRIBUTE) or ""
        trig = tuple(text.split())
        bad = [t for t in trig if t not in specs]
        if bad:
            raise ValueError(f"{name}: {TRIGGER_ATTRIBUTE} names {', '.join(bad)}, not a "
                             f"{period} ms message")
        triggers[name] = trig
    table: dict[str, Slot] = {}

    def resolve(name: str, path: tuple[str, ...]) -> Slot:
        if name in table:
            return table[name]
        if name in path:
            raise ValueError(f"{TRIGGER_ATTRIBUTE} cycle: {' -> '.join((*path, name))}")
        trig = triggers[name]
        if not trig:
            start = float(_attr(specs[name], START_ATTRIBUTE) or 0)
            slot = Slot(name, start, start + HOP_BUDGET_MS)
        else:
            ins = [resolve(t, (*path, name)) for t in trig]
            slot = Slot(name, min(s.start_ms for s in ins),
                        max(s.end_ms for s in ins) + HOP_BUDGET_MS, trig)
        if slot.end_ms > period:
            raise ValueError(f"{name}: slot ends at {slot.end_ms:g} ms, after the "
                             f"{period} ms period")
        table[name] = slot
        return slot

    for name in specs:
        resolve(name, ())
    return dict(sorted(table.items(), key=lambda kv: (kv[1].start_ms, kv[1].end_ms, kv[0])))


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
