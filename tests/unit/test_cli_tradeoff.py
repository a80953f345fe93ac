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
    assert doc["controllers"] == ["4wics", "locals-only", "centralized", "centralized-preview"]
    for name in doc["controllers"]:
        assert pt[name]["worst_dynamic_tire_load_ratio"] == max(
            pt[name]["dynamic_tire_load_ratio"].values())
        assert pt[name]["driver_rms"] < doc["passive"]["driver_rms"]
        assert pt[name]["max_travel_m"] > 0.0
    assert (out / "tradeoff.png").read_bytes()[:4] == b"\x89PNG"


def test_tradeoff_rejects_bad_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    assert main(["tradeoff", "--out", str(tmp_path), "--weights", "a,b"]) == 2
    assert "--weights" in capsys.readouterr().err


def test_tradeoff_sweeps_the_weight_of_every_design(monkeypatch: pytest.MonkeyPatch) -> None:
    import hil.sim.tradeoff as tradeoff

    seen = []
    real = tradeoff.write_calibrations

    def spy(params, out, s):  # type: ignore[no-untyped-def]
        seen.append((s.local.q_tire, s.central.q_tire))
        return real(params, out, s)

    monkeypatch.setattr(tradeoff, "write_calibrations", spy)
    doc = tradeoff.run_tradeoff([3e4, 1e5], duration_s=2.0)
    assert seen == [(3e4, 3e4), (1e5, 1e5)]
    lo, hi = doc["points"]
    # holding the road harder lowers the centralized designs' worst tire load
    for name in ("centralized", "centralized-preview"):
        assert hi[name]["worst_dynamic_tire_load_ratio"] < lo[name][
            "worst_dynamic_tire_load_ratio"], name
