"""Frame-level MicroPython build of a local node: raw frames in, raw frames out.

``DIR/NODE_mpy/`` holds the portable modules compiled to ``.mpy`` by ``mpy-cross``
(PyPI ``mpy-cross``): ``plan`` (the codec plan runtime), ``messages`` (the node's
message plans as literals, emitted from the DBC), ``secoc`` (MAC, freshness),
``local_core`` (the local ECU), ``frame_core`` (codec, counters, MACs, Status around
the core), ``fourwics_contract``; ``config.json`` (the core's calibration numbers, the
frame layer's tables and the node's pair keys) and ``main.py``: it reads
``inputs.jsonl`` (one instant a line, ``{"t_ns": ..., "frames": [{"id": ...,
"data": "HEX"}]}``, or golden lines holding one as ``"inputs"``) and writes
``outputs.jsonl`` (``{"frames": [...], "alloc_bytes": N}``: ``gc.mem_alloc()`` growth
of the step, garbage collection disabled during the run) and ``stats.json`` (the step
times, us). The semantics are the lockstep frame-level ECU's
(:class:`~firmware_py.ecu.frames.FrameEcu`), so it reproduces ``tests/golden/NODE.jsonl``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import firmware_py.comm.plan as plan_rt
import firmware_py.comm.secoc as secoc
import firmware_py.frame_core as frame_core
import firmware_py.local_core as local_core
import fourwics_contract
from firmware_py.comm.auth import database_auth
from firmware_py.comm.codec import get_database
from firmware_py.comm.plan_build import emit_module
from firmware_py.comm.secoc import KeyRing
from firmware_py.ecu import LocalEcu
from firmware_py.ecu.frames import STATUS_PERIOD_NS
from hil.deploy.micropython import local_ecu, portable_config

STATE_FILE = "secoc_state.json"  # a board's state-file path (default: beside main.py)
MODULES = {"plan.py": plan_rt, "secoc.py": secoc, "local_core.py": local_core,
           "frame_core.py": frame_core, "fourwics_contract.py": fourwics_contract}
MAIN_PY = '''\
"""Run the frame-level local ECU over inputs.jsonl -> outputs.jsonl (see mpy_frames)."""
import gc
import json
import time
from binascii import hexlify, unhexlify

from frame_core import FrameCodec, FrameNode, local_faults
from local_core import LocalCore
from messages import MESSAGES

COLLECT_ABOVE = 4 * 1024 * 1024  # bytes: collect between steps above this (8 MB heap)


def _clock_us():
    try:  # the WebAssembly port: ticks_us counts whole ms; the host's clock has us
        import js

        return lambda: js.performance.now() * 1000.0
    except ImportError:
        pass
    try:
        return time.ticks_us
    except AttributeError:
        return lambda: time.perf_counter() * 1e6


def read_state(config):
    path = config["frames"].get("state_path")
    if path:
        try:
            with open(path) as f:
                return json.load(f)
        except OSError:  # no state file: a first start
            pass
    return config["frames"].get("state")


def node_from(config, state):
    frames = dict(config["frames"])
    frames["state"] = state
    core = LocalCore(config["core"])
    codec = FrameCodec(MESSAGES, frames)
    return FrameNode(core, codec, local_faults, frames["status_period_ns"])


def save_state(node, path):
    # the board's non-volatile SecOC state, written when the freshness manager asks
    fvm = node.codec.freshness
    if path and fvm.persist_due:
        with open(path + ".tmp", "w") as f:
            json.dump(fvm.state(), f)
        import os

        os.rename(path + ".tmp", path)
        fvm.persisted()


def main():
    with open("config.json") as f:
        config = json.load(f)
    state = read_state(config)
    node = node_from(config, state)
    state_path = config["frames"].get("state_path")
    now_us = _clock_us()
    times = []
    with open("inputs.jsonl") as src:
        steps = []
        for line in src:
            line = line.strip()
            if line:
                step = json.loads(line)
                step = step.get("inputs", step)
                steps.append((step["t_ns"], [(x["id"], unhexlify(x["data"]))
                                             for x in step["frames"]]))
    # pass 1, allocation: gc.mem_alloc() around each step, collection disabled (and
    # run between steps only when the heap fills: never inside a measured step)
    results = []
    gc.collect()
    gc.disable()
    for t_ns, frames in steps:
        a0 = gc.mem_alloc()
        out = node.step(frames, t_ns)
        alloc = gc.mem_alloc() - a0
        results.append((out, alloc))
        save_state(node, state_path)
        if a0 + alloc > COLLECT_ABOVE:
            gc.collect()
    # pass 2, time: the same steps from the same start, without the allocation probes
    # (and without writing the state: pass 1 did)
    node = node_from(config, state)
    gc.collect()
    for t_ns, frames in steps:
        t0 = now_us()
        node.step(frames, t_ns)
        times.append(now_us() - t0)
        if gc.mem_alloc() > COLLECT_ABOVE:
            gc.collect()
    gc.enable()
    with open("outputs.jsonl", "w") as dst:
        for out, alloc in results:
            frames = [{"id": fid, "data": hexlify(data).decode().upper()} for fid, data in out]
            dst.write(json.dumps({"frames": frames, "alloc_bytes": alloc}))
            dst.write("\\n")
    with open("stats.json", "w") as f:
        json.dump({"steps": len(times), "step_us": times}, f)


main()
'''


@dataclass(frozen=True)
class FrameBuild:
    package_dir: Path
    files: int
    compiled: bool


def node_messages(ecu: LocalEcu) -> list[str]:
    """The messages the node receives or sends, by name."""
    db = get_database()
    return sorted(set(ecu.rx_messages) | set(db.tx_allowlist(ecu.dbc_node)))


def frame_config(ecu: LocalEcu, keys: KeyRing, state: dict[str, Any] | None = None,
                 state_path: str | None = None) -> dict[str, Any]:
    """What :class:`~firmware_py.frame_core.FrameCodec` needs, as JSON."""
    db = get_database()
    plans = database_auth(db)
    ids = [db.spec(n).frame_id for n in node_messages(ecu)]
    auth = {str(fid): plans[fid].entry for fid in ids if fid in plans}
    return {"node": ecu.dbc_node, "status_period_ns": STATUS_PERIOD_NS,
            "keys": [[s, r, keys.keys[(s, r)].key.hex()] for s, r in keys.pairs()],
            "auth": auth, "state": state, "state_path": state_path}


def messages_module(ecu: LocalEcu) -> str:
    """The node's message plans as a portable module of literals."""
    db = get_database()
    return emit_module([db.spec(n).plan for n in node_messages(ecu)],
                       source=f"the messages of {ecu.dbc_node}")


def portable_node(name: str, keys: KeyRing, calibration: str | Path | None = None,
                  vehicle_fingerprint: str | None = None, state_path: str | None = None
                  ) -> tuple[LocalEcu, dict[str, Any]]:
    """The CPython local ECU of ``name`` (lockstep: waits for its target until the
    instant ends) and the JSON config of its portable frame-level twin (``state_path``:
    where the board keeps its SecOC state)."""
    ecu = local_ecu(name, calibration, vehicle_fingerprint)
    ring = keys.for_nodes((ecu.dbc_node,))
    return ecu, {"core": portable_config(ecu),
                 "frames": frame_config(ecu, ring, None, state_path)}


def cpython_twin(name: str, keys: KeyRing) -> frame_core.FrameNode:
    """The portable frame-level local run on CPython (what MicroPython runs)."""
    ecu, config = portable_node(name, keys)
    ns: dict[str, Any] = {}
    exec(compile(messages_module(ecu), "messages.py", "exec"), ns)  # noqa: S102 - our module
    core = local_core.LocalCore(config["core"])
    codec = frame_core.FrameCodec(ns["MESSAGES"], config["frames"])
    return frame_core.FrameNode(core, codec, frame_core.local_faults, STATUS_PERIOD_NS)


def mpy_cross() -> str:
    """The ``mpy-cross`` executable; ValueError (one line) when it is not installed."""
    beside = Path(sys.executable).parent / "mpy-cross"  # a venv's, not on PATH
    exe = str(beside) if beside.is_file() else shutil.which("mpy-cross")
    if exe is None:
        raise ValueError("mpy-cross not found: install it (pip install mpy-cross, the dev "
                         "extra) to compile the MicroPython sources")
    return exe


def build_frame_micropython(name: str, out_dir: str | Path, keys: KeyRing,
                            calibration: str | Path | None = None,
                            vehicle_fingerprint: str | None = None,
                            compile_mpy: bool = True,
                            state_path: str = STATE_FILE) -> FrameBuild:
    """Write ``out_dir/NAME_mpy/`` (see the module doc); ``compile_mpy``: ship ``.mpy``
    (mpy-cross required) instead of the ``.py`` sources."""
    exe = mpy_cross() if compile_mpy else None
    ecu, config = portable_node(name, keys, calibration, vehicle_fingerprint,
                                state_path)
    pkg = Path(out_dir) / f"{name}_mpy"
    if pkg.exists():
        shutil.rmtree(pkg)
    src = Path(out_dir) / f"{name}_src"
    src.mkdir(parents=True, exist_ok=True)
    sources = {fname: Path(str(mod.__file__)).read_text() for fname, mod in MODULES.items()}
    sources["messages.py"] = messages_module(ecu)
    pkg.mkdir(parents=True)
    for fname, text in sources.items():
        (src / fname).write_text(text)
        if exe is None:
            (pkg / fname).write_text(text)
            continue
        target = pkg / (fname[:-3] + ".mpy")
        res = subprocess.run([exe, "-o", str(target), str(src / fname)], capture_output=True,
                             text=True, timeout=120)
        if res.returncode != 0:
            raise ValueError(f"mpy-cross {fname}: {res.stderr.strip().splitlines()[-1:]}")
    (pkg / "config.json").write_text(json.dumps(config))
    (pkg / "main.py").write_text(MAIN_PY)
    shutil.rmtree(src)
    return FrameBuild(pkg, len(list(pkg.iterdir())), exe is not None)


NODE_RUNNER = """\
// Run DIR/main.py in MicroPython (WebAssembly) with DIR's files in its in-memory FS.
import { loadMicroPython } from "@micropython/micropython-webassembly-pyscript";
import fs from "fs";
import path from "path";
const [dir, outDir, heapMb] = process.argv.slice(2);
const err = [];
const mp = await loadMicroPython({ heapsize: Number(heapMb) * 1024 * 1024,
                                   stdout: (l) => err.push(l), stderr: (l) => err.push(l) });
mp.FS.mkdir("/app");
for (const name of fs.readdirSync(dir)) {
  mp.FS.writeFile("/app/" + name, fs.readFileSync(path.join(dir, name)));
}
try {
  mp.runPython("import os, sys\\nos.chdir('/app')\\nsys.path.insert(0, '/app')\\nimport main");
} catch (e) {
  console.error(String(e.message || e) + "\\n" + err.join("\\n"));
  process.exit(1);
}
for (const name of ["outputs.jsonl", "stats.json"]) {
  fs.writeFileSync(path.join(outDir, name), mp.FS.readFile("/app/" + name, { encoding: "utf8" }));
}
"""


def run_frame_micropython(pkg: Path, inputs: Path, work: Path, heap_mb: int = 8
                          ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run ``pkg/main.py`` on the instants of ``inputs`` (inputs.jsonl or a golden file)
    in MicroPython under Node; (output lines, stats with the step times in us)."""
    from hil.deploy.micropython import ensure_micropython

    cache = ensure_micropython()
    stage = work / "app"
    stage.mkdir(parents=True, exist_ok=True)
    for part in pkg.iterdir():
        shutil.copyfile(part, stage / part.name)
    shutil.copyfile(inputs, stage / "inputs.jsonl")
    runner = cache / "fourwics_mpy_frames.mjs"  # next to node_modules: the import resolves
    runner.write_text(NODE_RUNNER)
    t0 = time.perf_counter()
    res = subprocess.run(["node", str(runner), str(stage), str(work), str(heap_mb)],
                         capture_output=True, text=True, timeout=1200)
    if res.returncode != 0:
        raise RuntimeError(f"MicroPython run failed: {res.stderr.strip()[-2000:]}")
    stats = json.loads((work / "stats.json").read_text())
    stats["process_s"] = time.perf_counter() - t0
    lines = [json.loads(t) for t in (work / "outputs.jsonl").read_text().splitlines() if t]
    return lines, stats
