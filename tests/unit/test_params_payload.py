"""Payload on the sprung body: mass, CG shift, inertias; plant-side only in the offline runner."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hil.sim.offline import SimConfig, result_metrics, run_offline
from plant_sim.params import GRAVITY_M_S2, PAPER, fingerprint, with_payload
from plant_sim.vehicle import static_equilibrium


def test_zero_payload_is_the_nominal_vehicle() -> None:
    assert with_payload(PAPER, 0.0) is PAPER
    assert SimConfig(payload_kg=0.0).plant_params is PAPER


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_bad_payload_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="payload"):
        with_payload(PAPER, bad)
    with pytest.raises(ValueError, match="payload"):
        SimConfig(payload_kg=bad)


def test_payload_at_the_seat_moves_the_cg_and_adds_inertia() -> None:
    m = 150.0
    p = with_payload(PAPER, m)
    a, b = PAPER.l_4_m, PAPER.l_3_m  # seat: forward and left of the nominal CG
    assert p.m_c_kg == PAPER.m_c_kg + m
    # axles and tracks stay where they are on the body
    assert p.wheelbase_m == pytest.approx(PAPER.wheelbase_m)
    assert p.track_m == pytest.approx(PAPER.track_m)
    # the new CG is the mass-weighted mean of the body CG (0, 0) and the payload (a, b)
    shift_fwd = PAPER.l_f_m - p.l_f_m
    shift_left = PAPER.l_2_m - p.l_2_m
    assert p.m_c_kg * shift_fwd == pytest.approx(m * a)
    assert p.m_c_kg * shift_left == pytest.approx(m * b)
    assert p.l_4_m == pytest.approx(a - shift_fwd)  # the seat did not move on the body
    # inertia about the old CG plus the point mass, moved to the new CG (parallel axis)
    assert p.I_y_kgm2 == pytest.approx(PAPER.I_y_kgm2 + m * a**2 - p.m_c_kg * shift_fwd**2)
    assert p.I_x_kgm2 == pytest.approx(PAPER.I_x_kgm2 + m * b**2 - p.m_c_kg * shift_left**2)
    assert p.I_z_kgm2 > PAPER.I_z_kgm2
    assert dataclasses.replace(p, name=PAPER.name) != PAPER
    assert fingerprint(p) != fingerprint(PAPER)


def test_static_loads_carry_the_payload_mostly_on_the_front_left() -> None:
    m = 150.0
    loads0 = static_equilibrium(PAPER)[1]
    loads = static_equilibrium(with_payload(PAPER, m))[1]
    assert loads.sum() - loads0.sum() == pytest.approx(m * GRAVITY_M_S2, rel=1e-9)
    extra = loads - loads0
    assert int(np.argmax(extra)) == 1  # FL: the seat is forward left of the CG
    # a payload at the CG shares the weight by the axle distances only
    at_cg = static_equilibrium(with_payload(PAPER, m, forward_m=0.0, left_m=0.0))[1]
    d = at_cg - loads0
    assert d[0] == pytest.approx(d[1]) and d[2] == pytest.approx(d[3])


def test_runner_keeps_the_nominal_calibration_for_a_heavier_plant() -> None:
    """The 4WICS calibration is tied to the nominal vehicle: a payload must not be refused."""
    base = SimConfig(scenario="iso-C", controller="4wics", speed_kmh=60.0, duration_s=2.0)
    heavy = dataclasses.replace(base, payload_kg=200.0)
    r0, r1 = run_offline(base), run_offline(heavy)
    assert r1.calibration_version == r0.calibration_version
    m0, m1 = result_metrics(r0), result_metrics(r1)
    assert m1["rms"]["driver"] != m0["rms"]["driver"]
    # the dynamic tire load ratio is taken against the heavier car's static loads
    assert r1.config.plant_params.m_c_kg == PAPER.m_c_kg + 200.0


def test_sim_payload_option_is_validated_and_reported(tmp_path, capsys) -> None:  # noqa: ANN001
    from hil import cli

    assert cli.main(["sim", "--payload-kg", "-1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--payload-kg must be a finite number >= 0 kg" in err and "\n" not in err
    out = tmp_path / "sim.json"
    assert cli.main(["sim", "--scenario", "bump", "--payload-kg", "80", "--quiet",
                     "--json", str(out)]) == 0
    import json

    cfg = json.loads(out.read_text())["config"]
    assert cfg["payload_kg"] == 80.0
    assert cfg["vehicle_fingerprint"] == fingerprint(PAPER)  # the nominal (calibration) car
