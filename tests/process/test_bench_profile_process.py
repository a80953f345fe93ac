"""The ``fourwics sim`` process profile: its phases add up to the process's wall time."""

from __future__ import annotations

import pytest

from hil.bench import profile


def test_sim_process_phases_and_imports() -> None:
    r = profile.profile_sim_process(duration_s=1.0)
    phases = r["phases"]
    assert {"run", "metrics", "DBC load and plan", "interpreter start-up and exit"} <= set(phases)
    assert sum(phases.values()) == pytest.approx(r["wall_s"])
    assert all(v >= 0.0 for k, v in phases.items() if k != "interpreter start-up and exit")
    packages = {row["package"] for row in r["imports"]}
    assert {"numpy", "cantools"} <= packages  # each watched package where it is first loaded


def test_sim_process_wall_runs_the_real_command() -> None:
    walls = profile.sim_process_wall(repeats=1, duration_s=0.5)
    assert len(walls) == 1 and walls[0] > 0.0
