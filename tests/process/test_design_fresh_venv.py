"""``fourwics design`` in a fresh venv installed from the lock reproduces the shipped
calibrations to 1e-9, and everything that venv holds is pinned by the lock.

The venv gets the project's runtime install (``pip install -c requirements.lock ROOT``:
the same pins as the README's dev install, without the dev tools); pip's cache makes a
repeated install fast (about 30-60 s here, most of it unpacking numpy, scipy and
matplotlib).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from json_tree import max_diff

pytestmark = [pytest.mark.process, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "requirements.lock"


def _run(cmd: list[str], cwd: Path, timeout: float = 900) -> str:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={**env, "PIP_DISABLE_PIP_VERSION_CHECK": "1"})
    assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def _pins() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version, f"not pinned: {line}"
            pins[name.lower().replace("_", "-")] = version
    return pins


def test_fresh_venv_from_the_lock_reproduces_the_shipped_calibrations(tmp_path: Path) -> None:
    pins = _pins()
    for dep in ("numpy", "scipy", "control", "slycot", "pytest", "ruff", "mypy", "hypothesis"):
        assert dep in pins, dep  # runtime and dev packages alike
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path)
    pip = str(venv / "bin" / "pip")
    _run([pip, "install", "-q", "-c", str(LOCK), str(ROOT)], tmp_path)
    frozen = _run([pip, "freeze", "--exclude-editable"], tmp_path).splitlines()
    for line in frozen:
        if line.startswith("fourwics"):  # the project itself (a local path)
            continue
        name, _, version = line.partition("==")
        assert pins.get(name.lower().replace("_", "-")) == version, \
            f"{line} is not what the lock pins"
    out = tmp_path / "cal"
    text = _run([str(venv / "bin" / "fourwics"), "design", "--out", str(out)], tmp_path)
    assert text.count("worst relative residual") == 3
    # each design's delay and its coupled closed loop's radius
    assert text.count("designed for D_apply 7 ms (runs at 7 ms): coupled closed loop") == 3
    for kind in ("4wics", "centralized", "centralized-preview"):
        new = json.loads((out / f"{kind}.json").read_text())
        shipped = json.loads((ROOT / "firmware_py" / "calibration" / f"{kind}.json")
                             .read_text())
        assert max_diff(new, shipped) <= 1e-9, kind
        assert new["design_check"]["riccati_worst_relative_residual"] <= 1e-10
        assert new["design_check"]["coupled_closed_loop_spectral_radius"] <= 0.995
