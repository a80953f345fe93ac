"""The frame-level local ECU built by ``fourwics firmware build --micropython`` (sources
compiled to ``.mpy`` by mpy-cross) reproduces the frozen golden vectors
``tests/golden/local_fr.jsonl`` byte for byte: on CPython (the same portable modules)
and on MicroPython (WebAssembly port under Node), reporting ``alloc_bytes`` per step.

The npm package is installed into ``FOURWICS_NPM_CACHE`` (default ~/.cache/fourwics/npm;
.ci/run installs it). The MicroPython test skips only when npm cannot reach its registry
here, and never when ``FOURWICS_REQUIRE`` lists ``micropython`` (CI).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_py.comm.keys import development_keys
from hil.deploy import mpy_frames
from hil.deploy.micropython import ensure_micropython
from hil.deploy.mpy_frames import cpython_twin, run_frame_micropython
from hil.sim.golden import GOLDEN_DIR, read_golden

pytestmark = [pytest.mark.process]
GOLDEN = GOLDEN_DIR / "local_fr.jsonl"


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mpy")
    res = subprocess.run([sys.executable, "-m", "hil.cli", "firmware", "build", "--node",
                          "local_fr", "--micropython", "--development-keys", "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out / "local_fr_mpy"


def test_sources_are_compiled(built: Path) -> None:
    assert sorted(p.name for p in built.iterdir()) == [
        "config.json", "fourwics_contract.mpy", "frame_core.mpy", "local_core.mpy",
        "main.py", "messages.mpy", "plan.mpy", "secoc.mpy"]
    assert all(p.read_bytes()[:1] == b"M" for p in built.glob("*.mpy"))  # .mpy header


def test_portable_twin_on_cpython_reproduces_the_golden_file() -> None:
    node = cpython_twin("local_fr", development_keys())
    steps = list(read_golden(GOLDEN))
    bad = [i for i, (t_ns, ins, outs, _tx) in enumerate(steps) if node.step(ins, t_ns) != outs]
    assert len(steps) >= 2000 and bad == [], bad[:5]


def test_missing_mpy_cross_is_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(mpy_frames.sys, "executable", str(tmp_path / "python"))
    monkeypatch.setattr(mpy_frames.shutil, "which", lambda name: None)
    with pytest.raises(ValueError, match="mpy-cross not found"):
        mpy_frames.build_frame_micropython("local_fr", tmp_path, development_keys())


def test_micropython_reproduces_the_golden_file(built: Path, tmp_path: Path,
                                                require) -> None:  # noqa: ANN001
    try:
        ensure_micropython()
    except RuntimeError as exc:
        require("micropython", f"MicroPython (npm package) not available here: {exc}")
    got, stats = run_frame_micropython(built, GOLDEN, tmp_path)
    want = [json.loads(line)["outputs"]["frames"] for line in GOLDEN.open()]
    assert len(got) == len(want) == stats["steps"]
    bad = [i for i, (g, w) in enumerate(zip(got, want, strict=True)) if g["frames"] != w]
    assert bad == [], f"{len(bad)} steps differ, first {bad[:5]}"
    assert all(isinstance(g["alloc_bytes"], int) and g["alloc_bytes"] >= 0 for g in got)
