"""MicroPython build of a local node: the portable core, its configuration, a main.py and
a golden file, and a runner for MicroPython's WebAssembly port under Node.

``DIR/NODE_mpy/``: ``local_core.py`` (:mod:`firmware_py.local_core`, unchanged) and
``fourwics_contract.py`` (:mod:`fourwics_contract`, the constants it imports),
``config.json`` (the frozen calibration of the corner as plain numbers: law matrices,
compensation, gate limits, freshness timeouts from the DBC cycle times) and ``main.py``
(reads ``inputs.jsonl`` in its working directory, one step per line ``{"now_ns": int,
"rx": [frame, ...]}``, writes ``outputs.jsonl``: the ``[name, signals]`` list each step
sends, and ``stats.json``: steps and step time). Non-finite values are the strings
``"nan"``, ``"inf"``, ``"-inf"`` (JSON has none).

``DIR/golden/NODE.jsonl``: ``{"inputs": ..., "outputs": ...}`` per step, outputs from
CPython's :class:`~firmware_py.ecu.local.LocalEcu` (the HIL ECU, not the portable
copy) on random and scenario inputs, stepped as a runner steps it on logical execution
time (a cycle's frames at its instant, an empty step at its give-up instant): stale and
lost messages, bad frames, NaN/inf and out-of-range values, every order of a cycle's
frames, a later cycle's frame before the earlier one completed.
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import firmware_py.local_core as local_core
import fourwics_contract
from firmware_py.calibration import default_calibration_path, load_calibration
from firmware_py.comm.codec import Decoded, DecodeStatus, get_database
from firmware_py.ecu import LocalEcu
from firmware_py.ecu.table import node

NPM_PACKAGE = "@micropython/micropython-webassembly-pyscript"
NPM_VERSION = "1.27.0"
CYCLE_NS = 20_000_000
MAIN_PY = '''\
"""Run the portable local ECU over inputs.jsonl (one step per line) -> outputs.jsonl."""
import json
import time

from local_core import LocalCore


def _num(v):
    if isinstance(v, str):
        return float(v)
    return v


def _frame(d):
    sig = {}
    for k, v in d["signals"].items():
        sig[k] = _num(v)
    return {"name": d["name"], "ok": d["ok"], "counter": d["counter"], "signals": sig}


def _clock_us():
    try:
        return time.ticks_us
    except AttributeError:
        return lambda: int(time.perf_counter() * 1e6)


def main():
    with open("config.json") as f:
        core = LocalCore(json.load(f))
    now_us = _clock_us()
    steps = 0
    total = 0
    worst = 0
    with open("inputs.jsonl") as src, open("outputs.jsonl", "w") as dst:
        for line in src:
            line = line.strip()
            if not line:
                continue
            step = json.loads(line)
            rx = [_frame(d) for d in step["rx"]]
            t0 = now_us()
            out = core.step(rx, step["now_ns"])
            dt = now_us() - t0
            total += dt
            worst = dt if dt > worst else worst
            steps += 1
            dst.write(json.dumps(out))
            dst.write("\\n")
    with open("stats.json", "w") as f:
        json.dump({"steps": steps, "step_us_total": total, "step_us_max": worst}, f)


main()
'''
NODE_RUNNER = '''\
// Run DIR/main.py in MicroPython (WebAssembly) with DIR's files in its in-memory FS.
import { loadMicroPython } from "@micropython/micropython-webassembly-pyscript";
import fs from "fs";
import path from "path";
const [dir, outDir] = process.argv.slice(2);
const err = [];
const mp = await loadMicroPython({ heapsize: 64 * 1024 * 1024, stdout: (l) => err.push(l),
                                   stderr: (l) => err.push(l) });
mp.FS.mkdir("/app");
for (const name of fs.readdirSync(dir)) {
  mp.FS.writeFile("/app/" + name, fs.readFileSync(path.join(dir, name)));
}
const t0 = performance.now();
try {
  mp.runPython("import os, sys\\nos.chdir('/app')\\nsys.path.insert(0, '/app')\\nimport main");
} catch (e) {
  console.error(String(e.message || e) + "\\n" + err.join("\\n"));
  process.exit(1);
}
const wall = (performance.now() - t0) / 1000;
for (const name of ["outputs.jsonl", "stats.json"]) {
  fs.writeFileSync(path.join(outDir, name), mp.FS.readFile("/app/" + name, { encoding: "utf8" }));
}
mp.runPython("import sys\\n_impl = sys.implementation.name + ' ' + sys.version");
const impl = mp.globals.get("_impl");
console.log(JSON.stringify({ wall_s: wall, implementation: impl }));
'''


@dataclass(frozen=True)
class MpyBuild:
    package_dir: Path
    golden: Path
    files: int
    steps: int


def local_ecu(name: str, calibration: str | Path | None = None,
              vehicle_fingerprint: str | None = None) -> LocalEcu:
    """The CPython local ECU of node ``name`` (a ``local_x``) with its calibration, checked
    against ``vehicle_fingerprint`` (None: the vehicle it names) and its kind."""
    spec = node(name)
    if spec.ecu is not LocalEcu or spec.wheel is None:
        raise ValueError(f"--micropython builds local nodes only (local_fr, local_fl, "
                         f"local_rr, local_rl), not {name!r}")
    path = Path(calibration) if calibration else default_calibration_path("4wics")
    cal = load_calibration(path, vehicle_fingerprint, "4wics")
    return LocalEcu(spec.wheel, cal)


def portable_config(ecu: LocalEcu) -> dict[str, Any]:
    """What :class:`~firmware_py.local_core.LocalCore` needs, as plain JSON numbers."""
    law, gate = ecu.layer.state, ecu.gate.core
    return {
        "wheel": ecu.wheel,
        "period_ns": ecu.period_ns,
        "give_up_ns": ecu.give_up_ns,
        "law": {"AB": [list(r) for r in law.AB], "CD0": list(law.CD0),
                "n_states": law.n_states, "comp_k": law.comp_k,
                "comp_leak": law.comp_leak, "comp_max_N": law.comp_max_N},
        "gate": {"hold_time_ns": gate.hold_time_ns, "decay_time_ns": gate.decay_time_ns,
                 "exponential": gate.exponential, "force_limit_N": gate.force_limit_N,
                 "force_rate_limit_N_per_s": gate.force_rate_limit_N_per_s,
                 "nominal_cycle_ns": gate.nominal_cycle_ns},
        "health_timeout_ns": {n: h.timeout_ns for n, h in ecu.health.items()},
        "max_consecutive_bad": min(h.config.max_consecutive_bad for h in ecu.health.values()),
    }


def _json_num(v: float) -> float | int | str:
    return v if isinstance(v, int) or math.isfinite(v) else str(v)


def _plain(v: Any) -> Any:
    if isinstance(v, float):
        return _json_num(v)
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


class _InputGen:
    """Random and scenario frames for one corner, in physical units."""

    def __init__(self, wheel: str, seed: int) -> None:
        self.w = wheel
        self.rng = random.Random(seed)
        self.counters: dict[str, int] = {}
        self.db = get_database()

    def _value(self, message: str, sig: str, wild: bool) -> float | int:
        spec = self.db.spec(message)
        s = next(g for g in spec.signals if g.name == sig)
        if sig == "CycleIndex" or s.scale == 1 and s.length_bits <= 8:
            return self.rng.randint(int(s.minimum), int(s.maximum))
        if wild:
            r = self.rng.random()
            if r < 0.3:
                return math.nan
            if r < 0.4:
                return math.inf if self.rng.random() < 0.5 else -math.inf
            return self.rng.choice((-1, 1)) * s.maximum * self.rng.uniform(2.0, 50.0)
        return self.rng.uniform(s.minimum, s.maximum) * self.rng.choice((1.0, 0.05, 0.01))

    def frame(self, message: str, cycle: int, *, ok: bool = True, wild: bool = False,
              ) -> dict[str, Any]:
        spec = self.db.spec(message)
        c = self.counters.get(message, 0)
        self.counters[message] = (c + 1) % 16
        sig: dict[str, float | int] = {}
        for name in sorted(spec.app_signals):
            sig[name] = cycle % 16 if name == "CycleIndex" else self._value(
                message, name, wild and self.rng.random() < 0.5)
        if not ok:
            return {"name": message, "ok": False, "counter": None, "signals": {}}
        return {"name": message, "ok": True, "counter": c, "signals": sig}


def golden_inputs(wheel: str, steps: int, seed: int = 0, give_up_ns: int = 9_000_000
                  ) -> list[dict[str, Any]]:
    """At least ``steps`` steps: normal cycles in random orders, then faults in segments;
    a cycle's frames at its instant (bad ones later in it), its give-up step after them."""
    g = _InputGen(wheel, seed)
    rng = g.rng
    sensor, status = f"WheelSensor_{wheel}", f"WheelStatus_{wheel}"
    out: list[dict[str, Any]] = []
    k = 0
    while len(out) < steps:
        phase = (k // 40) % 8  # 40-cycle segments: normal, lost target, stale sensor, ...
        t = k * CYCLE_NS
        target = phase != 1 and not (phase == 3 and rng.random() < 0.5)
        sensor_there = phase != 2
        ok = not (phase == 4 and rng.random() < 0.6)
        wild = phase == 5
        frames: list[tuple[int, dict[str, Any]]] = []  # (step time, frame)

        def at(f: dict[str, Any], t: int = t) -> int:  # a bad frame has no cycle: now
            return t if f["ok"] else t + rng.randint(100_000, 5_000_000)

        if target:
            tz = g.frame("CenterTargetsZ", k, ok=ok or rng.random() < 0.5, wild=wild)
            frames.append((at(tz), tz))
            if not (phase == 3 and rng.random() < 0.3):  # sometimes Z without its Y
                frames.append((t, g.frame("CenterTargetsY", k, wild=wild)))
        if sensor_there:
            ws = g.frame(sensor, k, ok=ok, wild=wild)
            frames.append((at(ws), ws))
        if rng.random() < 0.5:
            frames.append((t, g.frame(status, k)))
        if phase == 7 and rng.random() < 0.3:
            frames.append((t + 50_000, g.frame("Status_CENTER", k)))
        rng.shuffle(frames)
        frames.sort(key=lambda p: p[0])  # random order within the instant
        if phase == 6 and rng.random() < 0.5:
            # the next cycle's target before this one completed: it gives this one up
            frames.insert(rng.randint(0, len(frames)),
                          (t + CYCLE_NS, g.frame("CenterTargetsZ", k + 1)))
        last = out[-1]["now_ns"] if out else 0
        for when, f in frames:
            out.append({"now_ns": when, "rx": [f]})
            last = max(last, when)
        out.append({"now_ns": max(t + give_up_ns, last), "rx": []})  # the give-up instant
        k += 1
    return [_plain(s) for s in out]


def _decoded(f: dict[str, Any]) -> Decoded:
    fid = get_database().spec(f["name"]).frame_id
    if not f["ok"]:
        return Decoded(f["name"], fid, DecodeStatus.BAD_CRC)
    sig = {k: float(v) if isinstance(v, str) else v for k, v in f["signals"].items()}
    return Decoded(f["name"], fid, DecodeStatus.OK, sig, f["counter"])


def run_cpython(ecu: LocalEcu, inputs: list[dict[str, Any]]) -> list[list[Any]]:
    """What the CPython ECU sends per step (``[name, signals]`` lists, JSON-ready)."""
    ecu.reset()
    out = []
    for step in inputs:
        tx = ecu.step([_decoded(f) for f in step["rx"]], step["now_ns"])
        out.append(_plain([[n, {k: v for k, v in s.items()}] for n, s in tx]))
    return out


def build_micropython(name: str, out_dir: str | Path, calibration: str | Path | None = None,
                      vehicle_fingerprint: str | None = None, steps: int = 2000) -> MpyBuild:
    """Write ``out_dir/NAME_mpy/`` and ``out_dir/golden/NAME.jsonl`` (see module doc);
    the calibration as :func:`local_ecu` checks it."""
    ecu = local_ecu(name, calibration, vehicle_fingerprint)
    out = Path(out_dir)
    pkg = out / f"{name}_mpy"
    pkg.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(local_core.__file__, pkg / "local_core.py")
    shutil.copyfile(fourwics_contract.__file__, pkg / "fourwics_contract.py")
    (pkg / "config.json").write_text(json.dumps(portable_config(ecu), indent=1) + "\n")
    (pkg / "main.py").write_text(MAIN_PY)
    inputs = golden_inputs(ecu.wheel, steps, give_up_ns=ecu.give_up_ns)
    outputs = run_cpython(ecu, inputs)
    gold = out / "golden" / f"{name}.jsonl"
    gold.parent.mkdir(parents=True, exist_ok=True)
    with gold.open("w") as f:
        for i, o in zip(inputs, outputs, strict=True):
            f.write(json.dumps({"inputs": i, "outputs": o}, allow_nan=False) + "\n")
    return MpyBuild(pkg, gold, len(list(pkg.iterdir())), len(inputs))


# -- running it under MicroPython (WebAssembly, Node) -----------------------------------
def npm_cache_dir() -> Path:
    """Where the npm package is installed (``FOURWICS_NPM_CACHE``, else ~/.cache/fourwics/npm)."""
    env = os.environ.get("FOURWICS_NPM_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "fourwics" / "npm"


def ensure_micropython(cache: Path | None = None, timeout_s: float = 300.0) -> Path:
    """The npm package's folder, installed into ``cache`` if needed; RuntimeError saying why
    when Node/npm are missing or the registry cannot be reached."""
    cache = cache or npm_cache_dir()
    mjs = cache / "node_modules" / NPM_PACKAGE / "micropython.mjs"
    if mjs.is_file():
        return cache
    if shutil.which("node") is None or shutil.which("npm") is None:
        raise RuntimeError("node and npm are needed to run MicroPython (WebAssembly port)")
    cache.mkdir(parents=True, exist_ok=True)
    res = subprocess.run(["npm", "install", "--no-audit", "--no-fund", "--prefix", str(cache),
                          f"{NPM_PACKAGE}@{NPM_VERSION}"], capture_output=True, text=True,
                         timeout=timeout_s)
    if res.returncode != 0 or not mjs.is_file():
        tail = (res.stderr.strip().splitlines() or ["?"])[-1]
        raise RuntimeError(f"npm install {NPM_PACKAGE} failed (registry unreachable?): {tail}")
    return cache


def run_micropython(pkg: Path, inputs: list[dict[str, Any]], work: Path,
                    cache: Path | None = None) -> tuple[list[Any], dict[str, Any]]:
    """Run ``pkg/main.py`` on ``inputs`` in MicroPython; (outputs per step, stats)."""
    cache = ensure_micropython(cache)
    stage = work / "app"
    stage.mkdir(parents=True, exist_ok=True)
    for part in pkg.iterdir():
        shutil.copyfile(part, stage / part.name)
    with (stage / "inputs.jsonl").open("w") as f:
        for step in inputs:
            f.write(json.dumps(step) + "\n")
    runner = cache / "fourwics_mpy_run.mjs"  # next to node_modules: the import resolves
    runner.write_text(NODE_RUNNER)
    t0 = time.perf_counter()
    res = subprocess.run(["node", str(runner), str(stage), str(work)], capture_output=True,
                         text=True, timeout=600)
    if res.returncode != 0:
        raise RuntimeError(f"MicroPython run failed: {res.stderr.strip()[-2000:]}")
    stats = json.loads((work / "stats.json").read_text())
    stats.update(json.loads(res.stdout.strip().splitlines()[-1]))
    stats["process_s"] = time.perf_counter() - t0
    outputs = [json.loads(line) for line in (work / "outputs.jsonl").read_text().splitlines()
               if line.strip()]
    return outputs, stats


def compare(expected: Any, got: Any, rel: float = 1e-5, path: str = "") -> list[str]:
    """Differences beyond ``rel`` relative (absolute near zero: ``rel``); [] when equal."""
    if isinstance(expected, list) and isinstance(got, list):
        if len(expected) != len(got):
            return [f"{path}: {len(expected)} items, got {len(got)}"]
        out: list[str] = []
        for i, (a, b) in enumerate(zip(expected, got, strict=True)):
            out += compare(a, b, rel, f"{path}[{i}]")
        return out
    if isinstance(expected, dict) and isinstance(got, dict):
        if set(expected) != set(got):
            return [f"{path}: keys {sorted(expected)} != {sorted(got)}"]
        return [d for k in expected for d in compare(expected[k], got[k], rel, f"{path}.{k}")]
    if isinstance(expected, int | float) and isinstance(got, int | float):
        if math.isclose(expected, got, rel_tol=rel, abs_tol=rel):
            return []
        return [f"{path}: {expected} != {got}"]
    return [] if expected == got else [f"{path}: {expected!r} != {got!r}"]
