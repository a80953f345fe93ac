"""Center-layer design on the coupled car (design/preview.py): the simulator's loop is the
design check's loop (with the input delay), step E is stable, the feed-forward helps on
the design road, and the one cost it minimises is the one the reports evaluate."""

from __future__ import annotations

import json

import numpy as np
import pytest

from design.full_vehicle import decentralized_closed_loop_radius
from design.preview import CoupledLoop, LocalLoop, coupled_spectral_radius
from design.sampled import ControllerMatrices
from firmware_py.calibration import default_calibration_path
from plant_sim.params import PAPER


def shipped() -> dict:
    return json.loads(default_calibration_path("4wics").read_text())


def shipped_loops() -> list[LocalLoop]:
    cal = shipped()
    loops = []
    for w in ("FR", "FL", "RR", "RL"):
        e = cal["local"][w]
        c = e["controller"]
        ctrl = ControllerMatrices(*(np.array(c[k]) for k in "ABCD"), 0.02, 0.0)
        loops.append(LocalLoop(ctrl, e["sprung_mass_kg"], e["comp_gain"], e["comp_leak"]))
    return loops


@pytest.mark.parametrize("delay_s", [0.0, 0.007])
def test_step_e_free_loop_matches_the_four_locals_check(delay_s: float) -> None:
    """With step E off and no compensation, the simulator's one-period map (1 ms steps,
    the command from ``delay_s`` on) has the spectral radius of
    :func:`decentralized_closed_loop_radius` (an independent build at 20 ms)."""
    loops = [LocalLoop(lp.ctrl, lp.sprung_mass_kg, 0.0, 0.0) for lp in shipped_loops()]
    loop = CoupledLoop(PAPER, loops, 0.02, delay_s=delay_s)
    rho_sim = coupled_spectral_radius(loop, 0.0, 0.8)
    rho_ref = decentralized_closed_loop_radius(PAPER, [lp.ctrl for lp in loops], 0.02,
                                               delay_s=delay_s)
    assert rho_sim == pytest.approx(rho_ref, abs=2e-3)


@pytest.mark.parametrize("gain", [0.1, 0.3])
def test_step_e_loop_is_stable_on_the_coupled_car(gain: float) -> None:
    loop = CoupledLoop(PAPER, shipped_loops(), 0.02, delay_s=shipped()["apply_delay_s"])
    assert coupled_spectral_radius(loop, gain, 0.8) < 1.0
    assert coupled_spectral_radius(loop, 50.0, 0.8) > 1.0  # the check can fail


def test_shipped_design_check_records_the_feedforward_gain_and_stability() -> None:
    check = shipped()["center"]["design_check"]
    assert check["step_e_closed_loop_spectral_radius"] < 1.0
    r = check["rms_ratio_with_step_e_vs_zero_targets"]
    assert np.mean([r[s] for s in ("driver", "heave", "pitch", "roll")]) < 0.95
    # the target-size penalty keeps the targets mostly inside the CAN range (+/- 20 m/s^2,
    # saturated beyond): at least 2.5 sigma of headroom
    assert max(check["feedforward_target_rms_m_s2"]) < 20.0 / 2.5
