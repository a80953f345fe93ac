"""Calibrations: they load, match the vehicle, re-design reproducibly, and are stable."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from json_tree import max_diff

from design.calibrate import COUPLED_RADIUS_LIMIT, write_calibrations
from design.full_vehicle import lqg_problem as central_problem
from design.quarter_car import QuarterCar, lqg_problem
from design.sampled import ControllerMatrices, closed_loop_radius
from firmware_py.calibration import (
    DEFAULT_APPLY_DELAY_S,
    default_calibration_path,
    load_calibration,
)
from plant_sim.params import PAPER, fingerprint

KINDS = ("4wics", "centralized", "centralized-preview")


@pytest.fixture(scope="module")
def redesigned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("design")
    write_calibrations(PAPER, out)
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_shipped_calibration_loads_for_the_paper_vehicle(kind: str) -> None:
    cal = load_calibration(default_calibration_path(kind), expected_fingerprint=fingerprint(PAPER))
    assert cal.kind == kind
    assert cal.vehicle_fingerprint == fingerprint(PAPER)
    assert cal.control_period_s == pytest.approx(0.02)
    assert cal.calibration_version.startswith(kind)


@pytest.mark.parametrize("kind", KINDS)
def test_calibration_for_other_params_is_refused(kind: str) -> None:
    heavier = dataclasses.replace(PAPER, m_c_kg=800.0)
    with pytest.raises(ValueError, match="designed for vehicle .* run `fourwics design`"):
        load_calibration(default_calibration_path(kind), expected_fingerprint=fingerprint(heavier))


def test_non_finite_matrix_in_calibration_is_refused(tmp_path: Path) -> None:
    data = json.loads(default_calibration_path("4wics").read_text())
    data["local"]["FR"]["controller"]["A"][0][0] = float("nan")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="non-finite"):
        load_calibration(bad, fingerprint(PAPER))


@pytest.mark.parametrize("kind", KINDS)
def test_redesign_reproduces_the_shipped_files(redesigned: Path, kind: str) -> None:
    new = json.loads((redesigned / f"{kind}.json").read_text())
    shipped = json.loads(default_calibration_path(kind).read_text())
    assert max_diff(new, shipped) <= 1e-9


def _lti(d: dict[str, Any]) -> ControllerMatrices:
    return ControllerMatrices(np.array(d["A"]), np.array(d["B"]), np.array(d["C"]),
                              np.array(d["D"]), float(d["dt_s"]), 0.0)


def test_local_closed_loops_are_stable() -> None:
    data = json.loads(default_calibration_path("4wics").read_text())
    p = PAPER
    for i, wheel in enumerate(("FR", "FL", "RR", "RL")):
        loc = data["local"][wheel]
        qc = QuarterCar(p.decoupled_masses_kg[i], p.m_u_kg[i], p.k_m_N_m[i], p.c_m_Ns_m[i],
                        p.k_u_N_m[i])
        prob = lqg_problem(qc, _weights(data), 0.02, data["design_input_delay_s"])
        rho = closed_loop_radius(prob.Ad, prob.Bd, prob.Cy, prob.Dy, _lti(loc["controller"]),
                                 prob.Bprev)
        assert rho < 1.0, wheel
        assert rho == pytest.approx(loc["closed_loop_spectral_radius"], rel=1e-6)
        assert loc["strategy"] == ("hinf" if i < 2 else "lqg")  # the paper's split


def _weights(data: dict[str, Any]) -> Any:
    from design.quarter_car import LocalWeights

    return LocalWeights(**data["design"]["local"])


def test_centralized_closed_loop_is_stable() -> None:
    from design.full_vehicle import CentralWeights

    data = json.loads(default_calibration_path("centralized").read_text())
    prob = central_problem(PAPER, CentralWeights(**data["design"]["central"]), 0.02,
                           data["design_input_delay_s"])
    rho = closed_loop_radius(prob.Ad, prob.Bd, prob.Cy, prob.Dy, _lti(data["centralized"]),
                             prob.Bprev)
    assert rho < 1.0
    assert rho == pytest.approx(data["closed_loop_spectral_radius"], rel=1e-6)


def test_centralized_preview_closed_loop_is_stable() -> None:
    from design.central_preview import N_Y
    from design.full_vehicle import CentralWeights

    data = json.loads(default_calibration_path("centralized-preview").read_text())
    prob = central_problem(PAPER, CentralWeights(**data["design"]["central"]), 0.02,
                           data["design_input_delay_s"])
    c = _lti(data["centralized_preview"]["controller"])
    # road zero: the preview inputs are zero, the loop is plant + the measurement part
    y_part = ControllerMatrices(c.A, c.B[:, :N_Y], c.C, c.D[:, :N_Y], c.dt_s, 0.0)
    n = 16  # the plant states without the road
    rho = closed_loop_radius(prob.Ad[:n, :n], prob.Bd[:n], prob.Cy[:, :n], prob.Dy, y_part,
                             prob.Bprev[:n])
    assert rho < 1.0
    assert rho == pytest.approx(data["closed_loop_spectral_radius"], rel=1e-6)
    assert 0.0 < data["lq_closed_loop_spectral_radius"] < 1.0
    assert data["design"]["central"] == json.loads(
        default_calibration_path("centralized").read_text())["design"]["central"]  # one cost


def test_four_locals_are_stable_on_the_full_vehicle() -> None:
    data = json.loads(default_calibration_path("4wics").read_text())
    assert 0.0 < data["full_vehicle_closed_loop_spectral_radius"] < 1.0


@pytest.mark.parametrize("kind", KINDS)
def test_every_design_is_for_the_delay_it_runs_with(kind: str) -> None:
    data = json.loads(default_calibration_path(kind).read_text())
    assert data["design_input_delay_s"] == data["apply_delay_s"] == DEFAULT_APPLY_DELAY_S
    check = data["design_check"]
    assert check["input_delay_s"] == data["apply_delay_s"]
    assert 0.0 < check["coupled_closed_loop_spectral_radius"] <= COUPLED_RADIUS_LIMIT <= 0.995


def test_the_recorded_coupled_radius_is_the_loops_own() -> None:
    """An independent rebuild of each shipped design's coupled closed loop, with its
    delay (4WICS: the 1 ms coupled car with step (c) and step E as shipped), gives the
    radius ``design_check`` records."""
    from design.full_vehicle import CentralWeights, vehicle_closed_loop_radius
    from design.preview import CoupledLoop, LocalLoop, coupled_spectral_radius

    c4 = json.loads(default_calibration_path("4wics").read_text())
    loops = [LocalLoop(_lti(e["controller"]), e["sprung_mass_kg"], e["comp_gain"],
                       e["comp_leak"]) for e in c4["local"].values()]
    loop = CoupledLoop(PAPER, loops, 0.02, delay_s=c4["design_input_delay_s"])
    se = c4["center"]["step_e"]
    assert coupled_spectral_radius(loop, se["gain"], se["leak"]) == pytest.approx(
        c4["design_check"]["coupled_closed_loop_spectral_radius"], rel=1e-9)
    for kind, key in (("centralized", None), ("centralized-preview", "controller")):
        data = json.loads(default_calibration_path(kind).read_text())
        block = data["centralized"] if key is None else data["centralized_preview"][key]
        rho = vehicle_closed_loop_radius(PAPER, CentralWeights(**data["design"]["central"]),
                                         _lti(block), 0.02, data["design_input_delay_s"])
        assert rho == pytest.approx(
            data["design_check"]["coupled_closed_loop_spectral_radius"], rel=1e-9), kind


def test_a_design_over_the_radius_limit_is_refused() -> None:
    from design.calibrate import DesignSettings, coupled_check

    s = DesignSettings()
    assert coupled_check("x", 0.99, s, "loop")["coupled_closed_loop_spectral_radius"] == 0.99
    with pytest.raises(RuntimeError, match=r"spectral radius 0\.9990, above the limit"):
        coupled_check("centralized", 0.999, s, "loop")


@pytest.mark.parametrize("kind", KINDS)
def test_the_filters_assume_the_sensors_noise(kind: str) -> None:
    """The calibrations were designed for the noise the simulated sensor ECUs add."""
    from plant_sim.sensors import SENSOR_NOISE

    design = json.loads(default_calibration_path(kind).read_text())["design"]
    n = SENSOR_NOISE
    for w in (design["local"], design["central"]):
        assert (w["acc_noise_m_s2"], w["unsprung_acc_noise_m_s2"], w["defl_noise_m"],
                w["rate_noise_m_s"]) == (n.sprung_acc_m_s2, n.unsprung_acc_m_s2,
                                         n.susp_defl_m, n.susp_defl_rate_m_s)
    assert design["central"]["body_acc_noise_m_s2"] == n.body_acc_m_s2
    assert design["central"]["body_rot_acc_noise_rad_s2"] == n.body_rot_acc_rad_s2


def test_the_rear_filter_needs_the_coupling_force() -> None:
    """The trap: a delay-aware rear LQG whose Kalman filter trusts its quarter car
    destabilises the coupled car; with the coupling force as process noise it does not."""
    from design.calibrate import DesignSettings
    from design.preview import CoupledLoop, LocalLoop, coupled_spectral_radius
    from design.quarter_car import design_hinf, design_lqg

    s = DesignSettings()
    d = 0.01
    radii = []
    for noise in (0.0, s.coupling_force_N):
        loops = []
        for i in range(4):
            p = PAPER
            qc = QuarterCar(p.decoupled_masses_kg[i], p.m_u_kg[i], p.k_m_N_m[i],
                            p.c_m_Ns_m[i], p.k_u_N_m[i])
            ctrl = (design_hinf(qc, s.local, 0.02, s.coupling_force_N, delay_s=d)[0] if i < 2
                    else design_lqg(qc, s.local, 0.02, d, noise))
            loops.append(LocalLoop(ctrl, qc.m_s_kg, 0.0, s.comp_leak))
        radii.append(coupled_spectral_radius(CoupledLoop(PAPER, loops, 0.02, delay_s=d),
                                             0.0, 0.8))
    assert radii[0] > 1.0 > 0.995 > radii[1]


@pytest.mark.parametrize("kind", KINDS)
def test_design_check_records_every_riccati_residual_within_the_limit(kind: str) -> None:
    check = json.loads(default_calibration_path(kind).read_text())["design_check"]
    residuals = check["riccati_relative_residuals"]
    assert len(residuals) == (8 if kind == "4wics" else 2)  # two equations per controller
    assert check["riccati_worst_relative_residual"] == max(residuals.values())
    assert 0.0 < check["riccati_worst_relative_residual"] <= 1e-10
    assert check["riccati_residual_limit"] == 1e-10


def test_front_hinf_design_has_finite_gamma() -> None:
    data = json.loads(default_calibration_path("4wics").read_text())
    for wheel in ("FR", "FL"):
        gamma = data["local"][wheel]["gamma"]
        assert math.isfinite(gamma) and gamma > 0.0
