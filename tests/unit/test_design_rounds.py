"""The online redesign rounds compute the shipped controllers: at the design mass they
reproduce the shipped calibration, at another mass what ``fourwics design`` makes for
that vehicle; the taps follow the mass through the calibration's slope."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from design import online, rounds
from design.calibrate import DesignSettings, center_calibration, design_locals, local_loops
from design.full_vehicle import design_centralized
from firmware_py.calibration import default_calibration_path
from plant_sim.params import PAPER

WHEELS = ("FR", "FL", "RR", "RL")


def _rel(a: Any, b: Any) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.fixture(scope="module")
def shipped() -> dict[str, Any]:
    return json.loads(default_calibration_path("4wics").read_text())


def _state(cal: dict[str, Any], i: int) -> dict[str, int]:
    return {"gamma_index": online.gamma_index(cal["local"][WHEELS[i]]["gamma"])} if i < 2 \
        else {}


@pytest.mark.parametrize("i", range(4))
def test_local_round_reproduces_the_shipped_controller(shipped: dict[str, Any], i: int) -> None:
    s = DesignSettings()
    out = rounds.local_round(online.local_problem(PAPER, s, i), PAPER.decoupled_masses_kg[i],
                             _state(shipped, i))
    ctrl = shipped["local"][WHEELS[i]]["controller"]
    for k in "ABCD":
        assert _rel(out[k], ctrl[k]) <= 1e-8, k
    assert max(out["residuals"]) <= 1e-10
    if i < 2:
        assert out["gamma"] == pytest.approx(shipped["local"][WHEELS[i]]["gamma"], rel=1e-12)
        assert out["gamma_tests"] == 2  # the level confirmed: feasible, one step below not


@pytest.mark.parametrize("scale", [0.8, 1.2])
def test_rounds_at_another_mass_equal_the_design_for_that_vehicle(
        shipped: dict[str, Any], scale: float) -> None:
    s = DesignSettings()
    pm = online.with_mass(PAPER, PAPER.m_c_kg * scale)
    local, _, _ = design_locals(pm, s)
    for i in (0, 2):  # one front H-infinity, one rear LQG
        st = _state(shipped, i)  # last round's level: the nominal one
        out = rounds.local_round(online.local_problem(PAPER, s, i), pm.decoupled_masses_kg[i],
                                 st)
        for k in "ABCD":
            assert _rel(out[k], local[WHEELS[i]]["controller"][k]) <= 1e-8, (i, k)
        if i == 0:
            assert out["gamma"] == pytest.approx(local["FR"]["gamma"], rel=1e-12)
            assert st["gamma_index"] != _state(shipped, 0)["gamma_index"]  # it moved
    cen = rounds.center_round(online.center_problem(PAPER, s), pm.m_c_kg)
    _, ctrls, _ = design_locals(pm, s)
    ref, _ = center_calibration(pm, s, local_loops(pm, s, ctrls))
    assert _rel(cen["masses_kg"], ref["masses_kg"]) <= 1e-12
    assert _rel(cen["force_split_y"], ref["force_split_y"]) <= 1e-12
    for k in "ABCD":
        assert _rel(cen["lateral_reference"][k], ref["lateral_reference"][k]) <= 1e-10


def test_center_round_reproduces_the_shipped_center(shipped: dict[str, Any]) -> None:
    c = shipped["center"]
    out = rounds.center_round(online.center_problem(PAPER, DesignSettings(), c["preview"]),
                              PAPER.m_c_kg)
    assert _rel(out["masses_kg"], c["masses_kg"]) <= 1e-12
    assert _rel(out["force_split_y"], c["force_split_y"]) <= 1e-12
    for k in "ABCD":
        assert _rel(out["lateral_reference"][k], c["lateral_reference"][k]) <= 1e-10
    for k in ("front_own", "front_opp", "rear_own", "rear_opp"):
        assert out["taps"][k] == c["preview"][k]  # the slope adds nothing at the design mass
    heavier = rounds.center_round(online.center_problem(PAPER, DesignSettings(), c["preview"]),
                                  PAPER.m_c_kg * 1.1)
    assert heavier["taps"]["rear_own"] != c["preview"]["rear_own"]


def test_centralized_round_reproduces_the_shipped_controller() -> None:
    cal = json.loads(default_calibration_path("centralized").read_text())
    out = rounds.centralized_round(online.centralized_problem(PAPER, DesignSettings()),
                                   PAPER.m_c_kg)
    for k in "ABCD":
        assert _rel(out[k], cal["centralized"][k]) <= 1e-8, k
    assert max(out["residuals"]) <= 1e-10


@pytest.mark.slow
def test_centralized_round_at_another_mass_equals_the_design() -> None:
    pm = online.with_mass(PAPER, PAPER.m_c_kg * 1.2)
    s = DesignSettings()
    ref = design_centralized(pm, s.central, s.control_period_s, s.apply_delay_s)
    out = rounds.centralized_round(online.centralized_problem(PAPER, s), pm.m_c_kg)
    for k, v in zip("ABCD", (ref.A, ref.B, ref.C, ref.D), strict=True):
        assert _rel(out[k], v) <= 1e-8, k


def test_mass_sweep_covers_the_paper_range() -> None:
    m = online.mass_estimates(PAPER, 200)
    assert min(m) == pytest.approx(0.8 * PAPER.m_c_kg, rel=1e-3)
    assert max(m) == pytest.approx(1.2 * PAPER.m_c_kg, rel=1e-3)
