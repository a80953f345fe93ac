"""The portable local ECU under MicroPython (WebAssembly port under Node) gives what
CPython's LocalEcu gives, within float32 tolerance (1e-5 relative), on the golden file of
``fourwics firmware build --micropython`` (>= 1000 steps incl. stale, NaN, out of range).

The npm package is installed into ``FOURWICS_NPM_CACHE`` (default ~/.cache/fourwics/npm;
.ci/run installs it). The test skips only when npm cannot reach its registry here, and
never when ``FOURWICS_REQUIRE`` lists ``micropython`` (CI).
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from firmware_py.local_core import LocalCore
from hil.deploy.micropython import compare, ensure_micropython, run_micropython

pytestmark = [pytest.mark.process]


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mpy")
    res = subprocess.run([sys.executable, "-m", "hil.cli", "firmware", "build", "--node",
                          "local_fr", "--micropython", "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return out


def _golden(built: Path) -> tuple[list, list]:
    rows = [json.loads(line) for line in (built / "golden" / "local_fr.jsonl").open()]
    return [r["inputs"] for r in rows], [r["outputs"] for r in rows]


def test_golden_covers_the_faults(built: Path) -> None:
    inputs, outputs = _golden(built)
    assert len(inputs) >= 1000
    frames = [f for s in inputs for f in s["rx"]]
    assert any(not f["ok"] for f in frames)  # bad (CRC) frames
    assert any("nan" in map(str, f["signals"].values()) for f in frames)
    assert any(v in ("inf", "-inf") for f in frames for v in f["signals"].values())
    modes = Counter(o[1]["Mode"] for out in outputs for o in out if o[0] == "LocalCmd_FR")
    assert set(modes) == {0, 1, 2, 3}  # ACTIVE, HOLD (lost target), DECAY, PASSIVE
    forces = [o[1]["ForceCmd"] for out in outputs for o in out if o[0] == "LocalCmd_FR"]
    assert max(abs(f) for f in forces) > 1000.0  # out-of-range inputs drive the limiter
    # main.py's files are plain Python, no package
    assert sorted(p.name for p in (built / "local_fr_mpy").iterdir()) == [
        "config.json", "fourwics_contract.py", "local_core.py", "main.py"]


def test_portable_core_on_cpython_equals_local_ecu_exactly(built: Path) -> None:
    inputs, outputs = _golden(built)
    core = LocalCore(json.loads((built / "local_fr_mpy" / "config.json").read_text()))

    def frame(d: dict) -> dict:
        sig = {k: float(v) if isinstance(v, str) else v for k, v in d["signals"].items()}
        return {**d, "signals": sig}

    got = [json.loads(json.dumps(core.step([frame(d) for d in s["rx"]], s["now_ns"])))
           for s in inputs]
    assert compare(outputs, got, rel=0.0) == []


def test_micropython_outputs_equal_cpython(built: Path, tmp_path: Path, require) -> None:  # noqa: ANN001
    try:
        cache = ensure_micropython()
    except RuntimeError as exc:
        require("micropython", f"MicroPython (npm package) not available here: {exc}")
    inputs, outputs = _golden(built)
    got, stats = run_micropython(built / "local_fr_mpy", inputs, tmp_path, cache)
    assert stats["steps"] == len(inputs)
    assert "micropython" in str(stats["implementation"])
    diffs = compare(outputs, got, rel=1e-5)
    assert diffs == [], diffs[:10]
