"""Sweep grid parsing, case keys and the case store (unit tier, no simulation)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.sim import offline
from hil.sim.sweep import (
    CaseStore,
    SweepCase,
    SweepGrid,
    case_file_name,
    case_key,
    check_scheduler_address,
    parse_controllers,
    parse_payloads,
    parse_roads,
    parse_seeds,
    parse_speeds,
)
from plant_sim.params import PAPER, params_from_dict


def test_seeds_take_ranges_and_lists() -> None:
    assert parse_seeds("0-3") == (0, 1, 2, 3)
    assert parse_seeds("0-2, 7,10-11") == (0, 1, 2, 7, 10, 11)
    assert parse_seeds("5") == (5,)


@pytest.mark.parametrize(("text", "match"), [
    ("3-1", "empty"), ("", "empty grid"), (" , ", "empty grid"), ("1,,2", "empty item"),
    ("-1", "not a seed"), ("a", "not a seed"), ("0-3,2", "duplicate key"), ("1.5", "not a seed"),
])
def test_bad_seeds_are_refused(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_seeds(text)


def test_roads_are_kept_as_given_and_validated(tmp_path: Path) -> None:
    prof = tmp_path / "road.csv"
    prof.write_text("distance_m,left_m,right_m\n0,0,0\n100,0.01,0\n")
    assert parse_roads(f"iso-C,iso-h,bump,csv:{prof}") == ("iso-C", "iso-h", "bump",
                                                            f"csv:{prof}")
    with pytest.raises(ValueError, match="unknown road 'iso-Z'"):
        parse_roads("iso-C,iso-Z")
    with pytest.raises(ValueError, match="duplicate key.*'iso-c' repeats 'iso-C'"):
        parse_roads("iso-C,iso-c")
    with pytest.raises(ValueError, match="duplicate key"):  # the same ISO C road
        parse_roads("c-road,iso-C")
    with pytest.raises(ValueError, match="not found"):
        parse_roads(f"csv:{tmp_path / 'missing.csv'}")


def test_speeds_and_payloads() -> None:
    assert parse_speeds("40, 60.5") == (40.0, 60.5)
    assert parse_payloads("0,150") == (0.0, 150.0)
    for bad, match in (("0", "> 0"), ("nan", "> 0"), ("x", "not a number"),
                       ("50,50.0", "duplicate key")):
        with pytest.raises(ValueError, match=match):
            parse_speeds(bad)
    with pytest.raises(ValueError, match=">= 0 kg"):
        parse_payloads("0,-10")


def test_controllers_follow_the_runner_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    assert parse_controllers("4wics,Passive") == ("4wics", "passive")
    with pytest.raises(ValueError, match="unknown controller 'lqr'"):
        parse_controllers("lqr")
    monkeypatch.setattr(offline, "CONTROLLERS", (*offline.CONTROLLERS, "locals-only"))
    assert parse_controllers("locals-only") == ("locals-only",)


def test_scheduler_address_form() -> None:
    check_scheduler_address("tcp://10.0.0.5:8786")
    for bad in ("10.0.0.5:8786", "tcp://host", "http://h:1", "tcp://h:1/x"):
        with pytest.raises(ValueError, match="tcp://HOST:PORT"):
            check_scheduler_address(bad)


def test_grid_order_and_empty_axes() -> None:
    g = SweepGrid(("iso-C", "iso-D"), (40.0, 80.0), (0.0, 150.0), (0, 1, 2),
                  ("passive", "4wics"), 20.0)
    cases = g.cases()
    assert len(cases) == 2 * 2 * 2 * 3 * 2
    assert cases[0] == SweepCase("iso-C", 40.0, 0.0, 0, "passive", 20.0)
    assert cases[1].controller == "4wics" and cases[2].seed == 1
    assert cases[-1] == SweepCase("iso-D", 80.0, 150.0, 2, "4wics", 20.0)
    with pytest.raises(ValueError, match="empty grid"):
        SweepGrid((), (40.0,), (0.0,), (0,), ("4wics",))
    with pytest.raises(ValueError, match="duration"):
        SweepGrid(("iso-C",), (40.0,), (0.0,), (0,), ("4wics",), -1.0)


def test_case_keys_change_with_every_argument_and_the_vehicle() -> None:
    base = SweepCase("iso-C", 60.0, 0.0, 0, "4wics", 20.0)
    variants = [SweepCase("iso-D", 60.0, 0.0, 0, "4wics", 20.0),
                SweepCase("iso-C", 61.0, 0.0, 0, "4wics", 20.0),
                SweepCase("iso-C", 60.0, 50.0, 0, "4wics", 20.0),
                SweepCase("iso-C", 60.0, 0.0, 1, "4wics", 20.0),
                SweepCase("iso-C", 60.0, 0.0, 0, "passive", 20.0),
                SweepCase("iso-C", 60.0, 0.0, 0, "4wics", 21.0),
                SweepCase("iso-C", 60.0, 0.0, 0, "4wics", 20.0,
                          params_from_dict({"m_c_kg": 800.0}))]
    keys = {case_key(c) for c in [base, *variants]}
    assert len(keys) == 1 + len(variants)
    assert case_key(base) == case_key(SweepCase("iso-C", 60.0, 0.0, 0, "4wics", 20.0, PAPER))
    # default duration resolves to what sim uses, so None and 60 s are the same case
    assert case_key(SweepCase("iso-C", 60.0, 0.0, 0, "4wics")) == case_key(
        SweepCase("iso-C", 60.0, 0.0, 0, "4wics", 60.0))
    name = case_file_name(base, case_key(base))
    assert name.startswith("iso-C_v60_p0_s0_4wics_") and name.endswith(".json")


def test_csv_road_key_follows_the_file_content(tmp_path: Path) -> None:
    from hil.sim import sweep

    prof = tmp_path / "road.csv"
    prof.write_text("distance_m,left_m,right_m\n0,0,0\n100,0.01,0\n")
    case = SweepCase(f"csv:{prof}", 60.0, 0.0, 0, "passive", 1.0)
    k1 = case_key(case)
    prof.write_text("distance_m,left_m,right_m\n0,0,0\n100,0.02,0\n")
    sweep._file_sha256.cache_clear()
    assert case_key(case) != k1


def test_store_is_atomic_and_checks_the_key(tmp_path: Path) -> None:
    store = CaseStore(tmp_path)
    store.prepare()
    case = SweepCase("iso-C", 60.0, 0.0, 0, "4wics", 20.0)
    key = case_key(case)
    assert store.load(case, key) is None
    path = store.save(case, key, {"metrics": {"x": 1.5}})
    assert [p.name for p in store.dir.iterdir()] == [path.name]  # no temporary left
    doc = store.load(case, key)
    assert doc is not None and doc["metrics"] == {"x": 1.5} and doc["sweep_case"]["seed"] == 0
    path.write_text("{ truncated")  # a damaged file is not a finished case
    assert store.load(case, key) is None
    path.write_text(json.dumps({"sweep_key": "other"}))
    assert store.load(case, key) is None
