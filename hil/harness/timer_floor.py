"""The timer floor of the host: wake-up latency of an idle process, measured.

Before a HIL run starts, the orchestrator starts an idle process at the run's
SCHED_FIFO priority (as the nodes run) that sleeps to absolute instants ``interval_s``
apart and records how late it wakes (:func:`measure_timer_floor`), the way cyclictest
measures it: the least any node can be late to one of its instants. The report holds
its p50/p99/max beside the transport floor; the center target jitter target is a
ratio to both. Where RT is not permitted the process runs at normal priority and the
result says so.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

from hil.analysis.stats import p50_p99_max, percentile

DEFAULT_WAKEUPS = 2000
INTERVAL_S = 0.001  # between wake-ups (cyclictest's default interval)
TIMEOUT_S = 30.0  # wall time for the measuring process


def wake_latencies_ns(wakeups: int, interval_s: float) -> list[int]:
    """Sleep to ``wakeups`` instants ``interval_s`` apart; how late each wake-up was (ns)."""
    step = round(interval_s * 1e9)
    late: list[int] = []
    nxt = time.monotonic_ns() + step
    for _ in range(wakeups):
        left = nxt - time.monotonic_ns()
        if left > 0:
            time.sleep(left / 1e9)
        late.append(time.monotonic_ns() - nxt)
        nxt += step
    return late


def measure_here(wakeups: int, interval_s: float, priority: int) -> dict[str, Any]:
    """Measure in this process (SCHED_FIFO at ``priority`` where permitted)."""
    fifo = False
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            fifo = True
        except (OSError, AttributeError):
            pass
    late = wake_latencies_ns(wakeups, interval_s)
    return {"wakeups": wakeups, "interval_us": interval_s * 1e6, "priority": priority,
            "sched_fifo": fifo, "latency_us": p50_p99_max(late, 1e-3),
            "p999_us": percentile(late, 99.9, 1e-3),
            "method": "an idle process sleeping to absolute instants (like cyclictest)"}


def measure_timer_floor(priority: int = 0, wakeups: int = DEFAULT_WAKEUPS,
                        interval_s: float = INTERVAL_S) -> dict[str, Any]:
    """The timer floor, measured by a fresh idle process; ``latency_us`` None (with
    ``error``) when it could not be measured."""
    argv = [sys.executable, "-m", "hil.harness.timer_floor", "--priority", str(priority),
            "--wakeups", str(wakeups), "--interval-us", str(interval_s * 1e6)]
    try:
        res = subprocess.run(argv, capture_output=True, text=True, timeout=TIMEOUT_S,
                             check=True, stdin=subprocess.DEVNULL)
        data = json.loads(res.stdout)
    except (OSError, subprocess.SubprocessError, json.JSONDecodeError) as exc:
        return {"wakeups": wakeups, "priority": priority, "latency_us": None,
                "error": str(exc).splitlines()[0] if str(exc) else type(exc).__name__}
    return dict(data)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hil.harness.timer_floor``: measure and print the JSON."""
    ap = argparse.ArgumentParser(prog="python -m hil.harness.timer_floor")
    ap.add_argument("--priority", type=int, default=0)
    ap.add_argument("--wakeups", type=int, default=DEFAULT_WAKEUPS)
    ap.add_argument("--interval-us", type=float, default=INTERVAL_S * 1e6)
    args = ap.parse_args(argv)
    result = measure_here(args.wakeups, args.interval_us / 1e6, args.priority)
    sys.stdout.write(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
