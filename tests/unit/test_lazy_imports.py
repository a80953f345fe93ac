"""Start-up: the commands' modules import scipy only when a function needs it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _new_modules(statements: str) -> list[str]:
    code = ("import json, sys\nbefore = set(sys.modules)\n" + statements
            + "\nprint(json.dumps(sorted(set(sys.modules) - before)))\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, check=True)
    return json.loads(proc.stdout.splitlines()[-1])


def test_the_sim_command_and_the_metrics_import_no_scipy_until_used() -> None:
    new = _new_modules("import hil.cli.commands.sim, hil.sim.offline, hil.analysis.ride\n"
                       "import plant_sim.roads, plant_sim.vehicle")
    assert "hil.analysis.ride" in new and "plant_sim.roads" in new
    assert [m for m in new if m.split(".")[0] == "scipy"] == []
    used = _new_modules("import numpy as np\nfrom hil.analysis import ride\n"
                        "ride.wk_weighted_rms(np.ones(2000), 1000.0)")
    assert "scipy.signal" in used  # and the metric does load it when it runs
