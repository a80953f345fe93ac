"""What a run's log must hold before its targets mean anything, and an observer of the
nodes' LET misses that does not trust them.

* **Coverage**: every control-rate message that a node of the run sends (the DBC's
  senders of the run's nodes) is in the log in at least :data:`MIN_CYCLE_FRACTION` of
  the run's complete cycles (all but the last, which the run's end may cut), and so is
  each wheel's sensor -> command chain. An absent message is missing in every cycle,
  not "no counter gaps".
* **The observer**: each receiver's misses are its own records, judged on its own
  clock. The logger's receive times are a second witness on the same bus. For every
  receiver, every same-cycle input and feedback it gives up, and every complete cycle,
  the log must agree with the record: a frame the log never saw, or saw later than the
  give-up instant plus :data:`OBSERVER_TOLERANCE_NS`, is a recorded miss; a frame the
  log saw earlier than the give-up instant minus the tolerance is not. Within the
  tolerance either is possible (the logger and the receiver are one hop apart, and a
  receiver wakes a little after its instant). The inputs judged are the ones a record
  names with their give-up instants (``give_up_ms``), else the DBC's. A feedback input
  (given up at the period's end: ``LocalReport_x`` at the center, ``WheelStatus_x`` at a
  local) is recorded when it comes late, not when it never comes (a wheel answers only
  the commands it applied), so for those an absent frame is not judged.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from firmware_py.comm import codec
from firmware_py.comm.let import LetTable

# a message (or chain) present in fewer of a run's complete cycles than this fails
MIN_CYCLE_FRACTION = 0.99
# logger vs receiver: 1 ms, ten one-hop p99s of the udp_multicast bus here (~0.1 ms) and
# room for a receiver that wakes up to ~1 ms after its give-up instant on a loaded core
OBSERVER_TOLERANCE_NS = 1_000_000
# disagreements listed in the report (all are counted)
DISAGREEMENTS_LISTED = 20


def expected_messages(table: LetTable, senders: Iterable[str]) -> tuple[str, ...]:
    """The control-rate messages (``table``) that any DBC node in ``senders`` sends and,
    for a message sent in answer to others (its DBC ``SlotTrigger``), one of whose
    triggers is expected: a wheel's status answers a command, so a passive run has none."""
    db = codec.get_database()
    running = set(senders)
    sent = [m for m in table.messages() if running & set(db.spec(m).senders)]
    expected: set[str] = set()
    grew = True
    while grew:  # a trigger chain is at most a few messages long
        grew = False
        for m in sent:
            trig = table.triggers.get(m, ())
            if m not in expected and (not trig or any(t in expected for t in trig)):
                expected.add(m)
                grew = True
    return tuple(m for m in sent if m in expected)


def complete_cycles(cycles: int) -> int:
    """The cycles every message of a run of ``cycles`` cycles must have: all but the
    last (the run's end may come before its frames)."""
    return max(cycles - 1, 0)


def coverage(by_cycle: Mapping[str, Iterable[int]], expected: Iterable[str], cycles: int,
             chain_counts: Mapping[str, Mapping[str, int]] | None = None,
             min_fraction: float = MIN_CYCLE_FRACTION) -> dict[str, Any]:
    """Per expected message the complete cycles the log holds it in (``by_cycle``: its
    cycles), per chain and wheel its count, and ``missing``: one line for each below
    ``min_fraction`` of :func:`complete_cycles` (``passed`` when there are none and the
    run has a complete cycle)."""
    n = complete_cycles(cycles)
    need = min_fraction * n
    messages: dict[str, Any] = {}
    missing: list[str] = []
    for name in expected:
        got = sum(1 for k in set(by_cycle.get(name, ())) if 0 <= k < n)
        messages[name] = {"cycles": got, "fraction": got / n if n else None}
        if got < need or n == 0:
            missing.append(f"{name}: in {got} of {n} complete cycles"
                           + (" (absent from the log)" if name not in by_cycle else ""))
    chains: dict[str, Any] = {}
    for chain, wheels in (chain_counts or {}).items():
        chains[chain] = dict(wheels)
        missing += [f"chain {chain} {w}: {c} of {n} cycles" for w, c in wheels.items()
                    if c < need]
    return {"cycles": cycles, "complete_cycles": n, "min_fraction": min_fraction,
            "messages": messages, "chains": chains, "missing": missing,
            "passed": n > 0 and not missing}


def observe_misses(table: LetTable, arrivals_ns: Mapping[str, Mapping[int, int]],
                   records: Mapping[str, Mapping[str, Any]], expected: Iterable[str],
                   cycles: int, tolerance_ns: int = OBSERVER_TOLERANCE_NS
                   ) -> dict[str, Any]:
    """The receivers' LET records (``records``: DBC node -> its ``let`` record with
    ``misses`` and ``not_recorded``) against the log (``arrivals_ns``: message -> cycle ->
    its first frame's log time after the cycle's instant, ns), over the complete cycles
    of the ``expected`` messages. ``disagreements`` counts the cycles where they differ
    (the first :data:`DISAGREEMENTS_LISTED` listed); ``passed`` when there are none."""
    n = complete_cycles(cycles)
    sent = set(expected)
    listed: list[dict[str, Any]] = []
    by_kind = {"absent_not_recorded": 0, "late_not_recorded": 0, "in_time_but_recorded": 0}
    checked = 0
    for node, rec in sorted(records.items()):
        recorded = {(int(m["cycle"]), str(m["frame"])) for m in rec.get("misses", [])}
        complete = not rec.get("not_recorded")  # a truncated list cannot show a miss absent
        named = rec.get("give_up_ms")
        give_ups = ({str(m): round(float(v) * 1e6) for m, v in named.items()} if named else
                    {m: table.give_up[(node, m)] for m in table.inputs.get(node, frozenset())
                     | table.feedback.get(node, frozenset())})
        feedback = table.feedback.get(node, frozenset())
        for msg in sorted(set(give_ups) & sent):
            give_up = give_ups[msg]
            seen = arrivals_ns.get(msg, {})
            for k in range(n):
                checked += 1
                a = seen.get(k)
                missed = (k, msg) in recorded
                if a is None:
                    kind = (None if missed or not complete or msg in feedback
                            else "absent_not_recorded")
                elif a > give_up + tolerance_ns and not missed:
                    kind = "late_not_recorded" if complete else None
                elif a < give_up - tolerance_ns and missed:
                    kind = "in_time_but_recorded"
                else:
                    kind = None
                if kind is None:
                    continue
                by_kind[kind] += 1
                if len(listed) < DISAGREEMENTS_LISTED:
                    listed.append({"node": node, "cycle": k, "frame": msg, "kind": kind,
                                   "log_ms_after_instant": None if a is None else a / 1e6,
                                   "give_up_ms": give_up / 1e6})
    total = sum(by_kind.values())
    return {"tolerance_ms": tolerance_ns / 1e6, "receivers": sorted(records),
            "checked": checked, "disagreements": total, "by_kind": by_kind,
            "listed": listed, "passed": checked > 0 and total == 0}
