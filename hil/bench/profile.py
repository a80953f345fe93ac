"""Where the time of an offline run goes: ``fourwics bench --profile``.

Two views, both of 60 s of ISO C with 4WICS (what ``fourwics bench`` times):

* **in process** (:func:`profile_runner`): :func:`hil.sim.offline.run_offline` under
  :mod:`cProfile` (the DBC loaded and compiled before). Each function's own time goes to
  the area of its source file (:data:`AREAS`); the time of a function outside the
  project (a builtin, numpy's Python layer, ``hashlib``) goes to the areas of its
  callers, in proportion to the time each caller spent in it. cProfile's per-call
  overhead inflates call-heavy code (the Python side) against native code: the shares
  are a map, the wall time without the profiler is ``fourwics bench``'s.
* **the whole process** (:func:`profile_sim_process`): ``fourwics sim`` in a fresh
  interpreter with ``-X importtime`` and phase clocks: start-up and imports (each
  top-level package's cumulative import time), the DBC load and plan compilation, the
  run, the metrics and the report.

This module reads clocks and starts processes; firmware never does.
"""

from __future__ import annotations

import cProfile
import json
import os
import pstats
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# (area, predicate on a source file path relative to the project, or a pseudo file)
PROJECT_ROOT = Path(__file__).resolve().parents[2]
AREAS: tuple[tuple[str, Callable[[str], bool]], ...] = (
    ("MAC (HMAC-SHA256, freshness)", lambda f: f.endswith(("comm/secoc.py", "comm/auth.py"))),
    ("codec (pack, unpack, E2E, checks)", lambda f: f.startswith("<plan of") or f.endswith(
        ("comm/codec.py", "comm/plan.py", "comm/plan_build.py", "comm/e2e.py"))),
    ("plant: lateral tire loop", lambda f: f.endswith(("plant_sim/lateral.py",))
     or f == "plant_sim/vehicle.py:_advance_lateral"),
    ("plant: vertical (lifted blocks, numpy)", lambda f: f.startswith("plant_sim/")),
    ("ECU applications (firmware_py/ecu, controllers, gates)",
     lambda f: f.startswith(("firmware_py/", "fourwics_contract/"))),
    ("sensor ECUs, wheel bank (hil/rig)", lambda f: f.startswith("hil/rig/")),
    ("offline bus and runner (hil/sim/offline.py)", lambda f: f.startswith("hil/")),
)
OTHER = "other"


def _project_file(filename: str) -> str | None:
    """The path relative to the project of a profiled function's file, None outside."""
    if filename.startswith("<plan of"):
        return filename
    if not os.path.isabs(filename):  # "<string>" (dataclass methods), "<frozen ...>", "~"
        return None
    path = Path(filename).resolve()
    if "site-packages" in path.parts:  # a library, even in a venv inside the project
        return None
    try:
        return path.relative_to(PROJECT_ROOT).as_posix()
    except ValueError:
        return None


def _area_of(func: tuple[str, int, str]) -> str | None:
    rel = _project_file(func[0])
    if rel is None:
        return None
    key = f"{rel}:{func[2]}" if rel == "plant_sim/vehicle.py" else rel
    for name, match in AREAS:
        if match(key) or match(rel):
            return name
    return OTHER


def attribute(stats: pstats.Stats) -> dict[str, float]:
    """Seconds of own time per area (see the module doc), over every profiled function."""
    table: dict[Any, tuple[Any, ...]] = stats.stats  # type: ignore[attr-defined]
    shares: dict[Any, dict[str, float]] = {}

    def share_of(func: Any, depth: int = 0) -> dict[str, float]:
        # how a second spent in ``func`` splits over the areas
        got = shares.get(func)
        if got is not None:
            return got
        area = _area_of(func)
        if area is not None:
            got = {area: 1.0}
        else:
            callers = table[func][4] if func in table else {}
            total = sum(c[2] for c in callers.values()) if callers else 0.0
            got = {}
            if depth > 40 or not callers or total <= 0.0:
                got = {OTHER: 1.0}
            else:
                shares[func] = {OTHER: 1.0}  # a recursion guard while it is computed
                for caller, c in callers.items():
                    for a, w in share_of(caller, depth + 1).items():
                        got[a] = got.get(a, 0.0) + w * c[2] / total
        shares[func] = got
        return got

    out: dict[str, float] = {}
    for func, (_cc, _nc, tt, _ct, _callers) in table.items():
        for a, w in share_of(func).items():
            out[a] = out.get(a, 0.0) + w * tt
    return out


def profile_runner(duration_s: float = 60.0, seed: int = 0) -> dict[str, Any]:
    """The in-process runner under cProfile: seconds and shares per area."""
    from firmware_py.comm.codec import get_database
    from hil.sim.offline import SimConfig, run_offline

    # the DBC compiled and the imports a run makes at first use (scipy) done outside the
    # profile, by a short run before it: the process view has them
    get_database()
    run_offline(SimConfig(scenario="c-road", controller="4wics", duration_s=0.2, seed=seed))
    cfg = SimConfig(scenario="c-road", controller="4wics", duration_s=duration_s, seed=seed)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    run_offline(cfg)
    prof.disable()
    wall = time.perf_counter() - t0
    areas = attribute(pstats.Stats(prof))
    total = sum(areas.values())
    rows = sorted(areas.items(), key=lambda kv: -kv[1])
    return {"profiled_wall_s": wall, "profiled_s": total,
            "areas": [{"area": a, "s": s, "share": s / total if total else 0.0}
                      for a, s in rows]}


_PHASES = """
import json, sys, time
t0 = time.perf_counter()
from firmware_py.comm import codec
t1 = time.perf_counter()
db = codec.get_database()
db.warm(m.name for m in db.messages)
t2 = time.perf_counter()
from hil.cli.commands import sim as _sim  # noqa: F401 - the command's other imports
t3 = time.perf_counter()
import scipy.signal  # what the road generator and the ride metrics import at first use
t3s = time.perf_counter()
from hil.reports.sim import sim_report
from hil.sim.offline import SimConfig, run_offline
res = run_offline(SimConfig(scenario="c-road", controller="4wics", duration_s=%r, seed=0))
t4 = time.perf_counter()
report = sim_report(res, t4 - t3s)
t5 = time.perf_counter()
json.dumps(report, indent=1, allow_nan=False)
t6 = time.perf_counter()
print("PHASES " + json.dumps({"import the codec (cantools)": t1 - t0,
                             "DBC load and plan": t2 - t1,
                             "import the sim command (numpy, ...)": t3 - t2,
                             "import scipy.signal (road, metrics)": t3s - t3,
                             "run": t4 - t3s, "metrics": t5 - t4, "report": t6 - t5}))
"""
_IMPORT_RE = re.compile(r"^import time:\s+(\d+)\s+\|\s+(\d+)\s+\|( *)(\S+)\s*$")


WATCHED = ("numpy", "scipy", "cantools", "can", "matplotlib", "control", "mcap", "msgpack",
           "tqdm")


def _top_imports(stderr: str) -> list[dict[str, Any]]:
    # the import time (s) of each watched package where it is first imported (what it
    # pulls in then included), summed over its first imports
    stack: list[tuple[int, str]] = []
    merged: dict[str, float] = {}
    # importtime prints a module after its children: read backwards, a module's
    # ancestors are the shallower lines on the stack
    for line in reversed(stderr.splitlines()):
        m = _IMPORT_RE.match(line)
        if not m:
            continue
        depth, name, cum = len(m.group(3)), m.group(4), int(m.group(2)) / 1e6
        root = name.split(".")[0]
        while stack and stack[-1][0] >= depth:
            stack.pop()
        inside = any(r == root for _d, r in stack)
        stack.append((depth, root))
        if root in WATCHED and not inside:
            merged[root] = merged.get(root, 0.0) + cum
    # children come first in the output: a watched package's time may include another
    # one's first import (scipy pulls numpy in); the numbers are each package's as loaded
    rows = sorted(merged.items(), key=lambda kv: -kv[1])
    return [{"package": k, "s": v} for k, v in rows]


def profile_sim_process(duration_s: float = 60.0) -> dict[str, Any]:
    """``fourwics sim`` phases in a fresh interpreter: start-up, imports (the top-level
    packages' import times), DBC load and plan, run, metrics, report (s)."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-X", "importtime", "-c", _PHASES % duration_s],
                          capture_output=True, text=True, env=env, check=True)
    wall = time.perf_counter() - t0
    line = next(x for x in done.stdout.splitlines() if x.startswith("PHASES "))
    phases = json.loads(line[len("PHASES "):])
    phases["interpreter start-up and exit"] = wall - sum(phases.values())
    return {"wall_s": wall, "phases": phases, "imports": _top_imports(done.stderr),
            "note": "-X importtime adds about 10 % to the import phase"}


def sim_process_wall(repeats: int = 3, duration_s: float = 60.0) -> list[float]:
    """Wall time (s) of the whole ``fourwics sim`` process (``--json`` written), as a user
    runs it, ``repeats`` times."""
    walls = []
    with tempfile.TemporaryDirectory(prefix="fourwics-bench-sim-") as tmp:
        for i in range(repeats):
            out = Path(tmp) / f"sim{i}.json"
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "hil.cli", "sim", "--scenario", "c-road",
                            "--controller", "4wics", "--duration", f"{duration_s:g}",
                            "--quiet", "--json", str(out)],
                           capture_output=True, check=True)
            walls.append(time.perf_counter() - t0)
    return walls
