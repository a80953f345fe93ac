"""Logical execution time (LET) of the control-rate messages, derived from the DBC.

Control cycle ``k`` starts at the instant ``t_k = k T`` (``T``: the calibration's control
period, the DBC's shortest ``GenMsgCycleTime``). Every control-rate message has, in ns
after ``t_k``:

* a **release**: the earliest instant its frame of cycle ``k`` can be sent. A
  time-triggered message (no ``SlotTrigger``) is sent by the plant's sensor ECUs at its
  ``GenMsgStartDelayTime`` (schedule ``time-triggered``; 0 under ``burst``); a computed
  message (``SlotTrigger "IN [IN...]"``: the same-cycle inputs it is computed from) is
  released with the latest of its inputs.
* per receiver, a **give-up instant**: a frame that has not arrived by then is a counted
  miss with the receiver's fallback, and a frame arriving later is dropped as late:

  - an actuator (``WHEEL_x``) takes its same-cycle inputs (the commands) at
    ``D_apply``, the instant the command takes effect on the car;
  - another node gives its same-cycle inputs up one hop (``HOP_NS``) before its own
    outputs are due: the earliest give-up of its outputs at their receivers;
  - an input that is no same-cycle input (a report or status answering an output of the
    receiver: feedback) belongs to the next cycle's computation: given up at ``T``.

* a **window** (the slot the timing analysis checks in the log): from its release to
  its earliest same-cycle give-up (``T`` for feedback only).

With ``D_apply`` = 7 ms, ``T`` = 20 ms and the shipped DBC: BodyPreview [0, 5),
CenterTargetsZ/Y [0, 6), WheelSensor_x [1, 6) (burst: [0, 6)), BodyImu1/2 [0, 6),
LocalCmd_x and CentralCmd_x [1, 7), LocalReport_x and WheelStatus_x [1, 20).

Give-up instants are clamped at 0 (a zero ``D_apply`` is the offline runner's
zero-delay car, where nothing is ever late); :meth:`LetTable.check` refuses a table
with an empty window for a real-time run. Plain classes only (ports to MicroPython).
"""

from __future__ import annotations

import functools

from firmware_py.comm import codec
from firmware_py.comm.codec import CanDatabase
from fourwics_contract import WHEELS

START_ATTRIBUTE = "GenMsgStartDelayTime"
TRIGGER_ATTRIBUTE = "SlotTrigger"
HOP_NS = 1_000_000  # one hop's share of the chain (the chains' 1 ms target)
SCHEDULES = ("time-triggered", "burst")
ACTUATORS = tuple(f"WHEEL_{w}" for w in WHEELS)  # where a same-cycle input takes effect


def _attr(spec: codec.MessageSpec, name: str) -> str | int | float | None:
    attrs = spec.message.dbc.attributes if spec.message.dbc is not None else {}
    a = attrs.get(name)
    return None if a is None else a.value


def control_period_ns(db: CanDatabase | None = None) -> int:
    """The control period of the DBC: its shortest cycle time (20 ms)."""
    database = db or codec.get_database()
    return min(s.cycle_time_ns for s in database.messages if s.cycle_time_ms > 0)


class LetTable:
    """The LET instants of every control-rate message for one period, ``D_apply`` and
    schedule (see the module doc). Times in ns after the cycle's instant ``t_k``."""

    __slots__ = ("apply_delay_ns", "feedback", "give_up", "inputs", "period_ns", "release",
                 "schedule", "triggers", "window_end")

    def __init__(self, period_ns: int, apply_delay_ns: int, schedule: str = "time-triggered",
                 db: CanDatabase | None = None) -> None:
        if schedule not in SCHEDULES:
            raise ValueError(f"unknown schedule {schedule!r}; choose from {', '.join(SCHEDULES)}")
        if not 0 <= apply_delay_ns <= period_ns:
            raise ValueError(f"D_apply must be in [0, {period_ns}] ns, got {apply_delay_ns}")
        database = db or codec.get_database()
        self.period_ns = period_ns
        self.apply_delay_ns = apply_delay_ns
        self.schedule = schedule
        specs = {s.name: s for s in database.messages
                 if s.cycle_time_ns == control_period_ns(database)}
        self.triggers: dict[str, tuple[str, ...]] = {}
        for name, spec in specs.items():
            trig = tuple(str(_attr(spec, TRIGGER_ATTRIBUTE) or "").split())
            bad = [t for t in trig if t not in specs]
            if bad:
                raise ValueError(f"{name}: {TRIGGER_ATTRIBUTE} names {', '.join(bad)}, not a "
                                 "control-rate message")
            self.triggers[name] = trig
        self.release: dict[str, int] = {}
        for name in specs:
            self._release(name, specs, ())
        # same-cycle inputs and feedback of every receiving node
        self.inputs: dict[str, frozenset[str]] = {}
        self.feedback: dict[str, frozenset[str]] = {}
        for node in database.nodes:
            outs = [n for n, s in specs.items() if node in s.senders]
            rx = {n for n, s in specs.items() if node in s.receivers}
            same = {t for o in outs for t in self.triggers[o]} & rx
            self.inputs[node] = frozenset(same)
            self.feedback[node] = frozenset(rx - same)
        self.give_up: dict[tuple[str, str], int] = {}
        for node in database.nodes:
            for m in self.inputs[node]:
                self.give_up[(node, m)] = self._same_cycle_give_up(node, specs, ())
            for m in self.feedback[node]:
                self.give_up[(node, m)] = period_ns
        self.window_end: dict[str, int] = {}
        for name, spec in specs.items():
            ends = [self.give_up[(r, name)] for r in spec.receivers
                    if name in self.inputs.get(r, ())]
            self.window_end[name] = min(ends) if ends else period_ns

    def _release(self, name: str, specs: dict[str, codec.MessageSpec],
                 path: tuple[str, ...]) -> int:
        if name in self.release:
            return self.release[name]
        if name in path:
            raise ValueError(f"{TRIGGER_ATTRIBUTE} cycle: {' -> '.join((*path, name))}")
        trig = self.triggers[name]
        if trig:
            rel = max(self._release(t, specs, (*path, name)) for t in trig)
        elif self.schedule == "burst":
            rel = 0
        else:
            rel = round(float(_attr(specs[name], START_ATTRIBUTE) or 0) * 1e6)  # ms -> ns
        self.release[name] = rel
        return rel

    def _same_cycle_give_up(self, node: str, specs: dict[str, codec.MessageSpec],
                            path: tuple[str, ...]) -> int:
        if node in ACTUATORS:
            return self.apply_delay_ns
        if node in path:
            raise ValueError(f"LET cycle through {' -> '.join((*path, node))}")
        due = self.period_ns  # outputs nobody needs within the cycle
        for o, spec in specs.items():
            if node not in spec.senders:
                continue
            for r in spec.receivers:
                if o in self.inputs.get(r, ()):
                    due = min(due, self._same_cycle_give_up(r, specs, (*path, node)))
        return max(due - HOP_NS, 0)

    # -- queries -----------------------------------------------------------------------
    def give_up_ns(self, node: str, message: str) -> int | None:
        """When ``node`` gives up ``message`` of cycle k (ns after t_k; None: not a
        control-rate input of ``node``)."""
        return self.give_up.get((node, message))

    def input_give_up_ns(self, node: str) -> int:
        """The give-up instant of ``node``'s same-cycle inputs (they share one)."""
        ins = self.inputs.get(node)
        if not ins:
            raise ValueError(f"{node} has no same-cycle inputs")
        return self.give_up[(node, next(iter(ins)))]

    def window_ns(self, message: str) -> tuple[int, int]:
        """``(release, end)`` of ``message`` (ns after t_k): its slot in the log."""
        return self.release[message], self.window_end[message]

    def messages(self) -> tuple[str, ...]:
        """The control-rate messages, by release then window end."""
        return tuple(sorted(self.release, key=lambda n: (self.release[n],
                                                          self.window_end[n], n)))

    def check(self) -> None:
        """ValueError naming the first message whose window is empty (``D_apply`` too
        short for the schedule: a real-time run would miss it every cycle)."""
        for name in self.messages():
            rel, end = self.window_ns(name)
            if end <= rel:
                raise ValueError(
                    f"D_apply {self.apply_delay_ns / 1e6:g} ms leaves no window for {name} "
                    f"(released at {rel / 1e6:g} ms, given up at {end / 1e6:g} ms after the "
                    f"instant, schedule {self.schedule}); use a calibration with a longer "
                    "apply_delay_s")


@functools.lru_cache(maxsize=16)
def let_table(period_ns: int, apply_delay_ns: int, schedule: str = "time-triggered"
              ) -> LetTable:
    """The :class:`LetTable` of the shipped DBC (cached)."""
    return LetTable(period_ns, apply_delay_ns, schedule)
