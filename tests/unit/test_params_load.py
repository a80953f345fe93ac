"""Vehicle parameter sets: Table 1 values, overrides from dicts and JSON files, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from plant_sim.params import PAPER, VehicleParams, load_params, params_from_dict


def test_paper_set_is_table_1() -> None:
    p = PAPER
    assert (p.m_p_kg, p.c_p_Ns_m, p.k_p_N_m, p.m_c_kg) == (75.0, 12829.0, 8791.0, 730.0)
    assert (p.I_y_kgm2, p.I_x_kgm2, p.I_z_kgm2) == (1230.0, 1230.0, 460.0)
    assert p.m_u_kg == (40.0, 40.0, 35.5, 35.5)
    assert p.c_m_Ns_m == (1290.0, 1290.0, 1620.0, 1620.0)
    assert p.k_m_N_m == (19960.0, 19960.0, 17500.0, 17500.0)
    assert p.k_u_N_m == (175500.0,) * 4
    assert (p.l_f_m, p.l_r_m, p.l_1_m, p.l_2_m, p.l_3_m, p.l_4_m) == (
        1.011, 1.803, 0.761, 0.761, 0.755, 0.755)
    assert p.travel_limit_m == 0.1
    # Eqs. 22-25: the four decoupled masses add up to m_c
    assert sum(p.decoupled_masses_kg) == pytest.approx(p.m_c_kg)


def test_overrides_from_dict_and_file(tmp_path: Path) -> None:
    p = params_from_dict({"c_p_Ns_m": 1282.9, "m_u_kg": [41, 41, 36, 36], "tire": {"D": 0.9}})
    assert p.c_p_Ns_m == 1282.9 and p.m_u_kg == (41.0, 41.0, 36.0, 36.0)
    assert p.tire.D == 0.9 and p.tire.B == PAPER.tire.B
    assert p.k_p_N_m == PAPER.k_p_N_m
    f = tmp_path / "soft_seat.json"
    f.write_text(json.dumps({"c_p_Ns_m": 1282.9}))
    q = load_params(f)
    assert q.name == "soft_seat" and q.c_p_Ns_m == 1282.9
    assert load_params(None) is PAPER and load_params("paper") is PAPER


@pytest.mark.parametrize("data, match", [
    ({"m_c": 700.0}, "unknown vehicle parameter"),
    ({"k_m_N_m": [1.0, 2.0, 3.0]}, "four"),
    ({"k_m_N_m": 19960.0}, "four"),
    ({"m_c_kg": math.nan}, "not finite"),
    ({"l_f_m": math.inf}, "not finite"),
    ({"k_u_N_m": [1.0, 1.0, math.nan, 1.0]}, "not finite"),
    ({"m_c_kg": -1.0}, "> 0"),
    ({"m_c_kg": "heavy"}, "m_c_kg"),
    ({"m_c_kg": [730.0]}, "m_c_kg"),
    ({"c_m_Ns_m": [-1.0, 0.0, 0.0, 0.0]}, ">= 0"),
    ({"bump_stop_k_N_m": -5.0}, ">= 0"),
    ({"tire": {"F": 1.0}}, "unknown tire parameter"),
    ({"tire": {"B": math.nan}}, "finite"),
    ({"tire": 3.0}, "tire"),
])
def test_bad_overrides_raise_value_error(data: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        params_from_dict(data)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not found"):
        load_params(tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text("{ not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_params(broken)
    listing = tmp_path / "list.json"
    listing.write_text("[1, 2]")
    with pytest.raises(ValueError, match="JSON object"):
        load_params(listing)
    nan = tmp_path / "nan.json"
    nan.write_text('{"k_p_N_m": NaN}')  # Python's json accepts NaN: must still be rejected
    with pytest.raises(ValueError, match="not finite"):
        load_params(nan)
    unknown = tmp_path / "unknown.json"
    unknown.write_text('{"mass": 1}')
    with pytest.raises(ValueError, match="unknown vehicle parameter"):
        load_params(unknown)


def test_direct_construction_is_validated() -> None:
    with pytest.raises(ValueError):
        VehicleParams(m_u_kg=(40.0, 40.0, 35.5))  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        VehicleParams(I_z_kgm2=0.0)
