"""A built wheel works outside the repository: DBC and calibrations are package data.

Builds the wheel, installs it in a fresh venv (no system site-packages; dependencies
from the configured local package index) and runs ``fourwics dbc``, a short ``sim`` and
a short lockstep ``hil`` from an unrelated directory. About 90 s here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from design.calibrate import CALIBRATION_VERSION

pytestmark = [pytest.mark.process, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


def _run(cmd: list[str], cwd: Path, timeout: float = 300) -> str:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": ""})
    assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def test_wheel_runs_dbc_sim_and_hil_from_another_directory(tmp_path: Path) -> None:
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels),
          str(ROOT)], tmp_path)
    (wheel,) = wheels.glob("fourwics-*.whl")
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path)
    _run([str(venv / "bin" / "pip"), "install", "-q", str(wheel)], tmp_path, timeout=600)
    work = tmp_path / "elsewhere"
    work.mkdir()
    fourwics = str(venv / "bin" / "fourwics")
    out = _run([fourwics, "dbc"], work)
    assert "site-packages" in out and "LocalCmd_FR" in out
    _run([fourwics, "sim", "--scenario", "bump", "--duration", "0.5", "--quiet",
          "--json", "sim.json"], work)
    sim = json.loads((work / "sim.json").read_text())
    assert sim["calibration_version"] == f"4wics-paper-{CALIBRATION_VERSION}"
    port = 30000 + (os.getpid() * 7) % 20000
    _run([fourwics, "hil", "--scenario", "bump", "--duration", "1", "--clock", "lockstep",
          "--bus", f"udp_multicast:239.74.163.2@{port}", "--out", "hil"], work, timeout=300)
    res = json.loads((work / "hil" / "nodes" / "plant_result.json").read_text())
    assert res["completed"] and res["cycles"] == 50
    assert (work / "hil" / "run.mcap").stat().st_size > 0
