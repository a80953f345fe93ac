"""``fourwics tradeoff`` and the ``paper-loaded`` parameter set."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main
from plant_sim.params import PAPER, PAPER_LOADED, fingerprint, load_params


def test_paper_loaded_is_table_1_with_occupants() -> None:
    p = load_params("paper-loaded")
    assert p is PAPER_LOADED and p.name == "paper-loaded"
    assert p.m_c_kg == pytest.approx(PAPER.m_c_kg + 300.0)
    assert p.I_y_kgm2 / PAPER.I_y_kgm2 == pytest.approx(p.m_c_kg / PAPER.m_c_kg)
    assert p.k_m_N_m == PAPER.k_m_N_m and p.l_f_m == PAPER.l_f_m
    assert fingerprint(p) != fingerprint(PAPER)


def test_tradeoff_writes_points_and_a_figure(tmp_path: Path) -> None:
    out = tmp_path / "t"
    assert main(["tradeoff", "--out", str(out), "--duration", "3", "--weights", "6e4"]) == 0
    doc = json.loads((out / "tradeoff.json").read_text())
    assert [p["q_tire"] for p in doc["points"]] == [6e4]
    pt = doc["points"][0]
    for name in ("4wics", "locals-only"):
        assert pt[name]["worst_dynamic_tire_load_ratio"] == max(
            pt[name]["dynamic_tire_load_ratio"].values())
        assert pt[name]["driver_rms"] < doc["passive"]["driver_rms"]
    assert (out / "tradeoff.png").read_bytes()[:4] == b"\x89PNG"


def test_tradeoff_rejects_bad_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    assert main(["tradeoff", "--out", str(tmp_path), "--weights", "a,b"]) == 2
    assert "--weights" in capsys.readouterr().err
