"""The centralized-preview design: residuals, stability, chain layout, and that the preview
gains lower the design cost on a road the design never saw."""

from __future__ import annotations

import json

import numpy as np
import pytest

from design.central_preview import (
    AugmentedModel,
    PreviewChainSettings,
    chain_lengths,
    design_central_preview,
    linear_cost,
)
from design.full_vehicle import CentralWeights
from design.riccati import RESIDUAL_LIMIT
from firmware_py.calibration import default_calibration_path
from plant_sim.params import PAPER
from plant_sim.roads import make_road

DT = 0.02
V = 60.0 / 3.6


@pytest.fixture(scope="module")
def road_heights() -> np.ndarray:
    """Corner road heights every period of an ISO C road (seed 11: not the evaluation's)."""
    road = make_road("c-road", speed_kmh=60.0, duration_s=16.0, seed=11, params=PAPER)
    return np.asarray(road.heights(np.arange(801) * DT))


def test_chains_reach_the_wheelbase_delay() -> None:
    # 2.814 m at 16.7 m/s is 0.169 s: the rear chain reaches 8 periods ahead
    assert chain_lengths(PAPER, V, DT, 0.0) == (1, 9)
    assert chain_lengths(PAPER, V, DT, 3.0) == (1 + int(3.0 / V / DT), 1 + int(5.814 / V / DT))
    assert chain_lengths(PAPER, V, DT, 0.0, rear_horizon=0) == (1, 1)


def test_design_residuals_and_closed_loop() -> None:
    d = design_central_preview(PAPER, CentralWeights(), DT, V)
    for name, r in d.ctrl.residuals:
        assert r <= RESIDUAL_LIMIT, name
    assert 0.0 < d.ctrl.closed_loop_spectral_radius < 1.0
    assert 0.0 < d.lq_spectral_radius < 1.0
    assert d.ctrl.B.shape[1] == 20 + 2 * (d.n_front + d.n_rear)
    # the gains on the rear road ahead are not zero: the preview is used
    ahead = d.preview_gains[:, 2 * d.n_front + 2:]
    assert np.abs(ahead).max() > 1e3  # N per m of road


def test_augmented_model_moves_the_chains_and_integrates_the_road() -> None:
    m = AugmentedModel(PAPER, CentralWeights(), DT, 1, 3)
    o = 20  # chains after x (16) and u_prev (4)
    xi = np.zeros(m.n)
    xi[o + 2:o + 8] = [0.01, 0.02, 0.03, 0.04, 0.05, 0.06]  # R_0..R_2 (right, left)
    nxt = m.Phi @ xi
    np.testing.assert_allclose(nxt[o + 2:o + 6], xi[o + 4:o + 8])  # shifted by one period
    # the rear road velocity over the period is the chain difference
    np.testing.assert_allclose(m.Mw @ xi, [0.0, 0.0, 1.0, 1.0], atol=1e-12)
    assert np.all(np.linalg.eigvalsh(m.Q) > -1e-9 * np.abs(m.Q).max())


def test_preview_lowers_the_cost_against_no_preview(road_heights: np.ndarray) -> None:
    w = CentralWeights()
    full = design_central_preview(PAPER, w, DT, V)
    none = design_central_preview(PAPER, w, DT, V, s=PreviewChainSettings(rear_horizon=0))
    c_full = linear_cost(PAPER, w, full, road_heights)
    c_none = linear_cost(PAPER, w, none, road_heights)
    c_blind = linear_cost(PAPER, w, full, road_heights, blind_future=True)
    assert c_full < 0.9 * c_none
    assert c_full < 0.9 * c_blind


def test_shipped_calibration_is_this_design() -> None:
    data = json.loads(default_calibration_path("centralized-preview").read_text())
    d = design_central_preview(PAPER, CentralWeights(**data["design"]["central"]), DT,
                               data["design_speed_m_s"], data["design"]["preview_lookahead_m"],
                               PreviewChainSettings(**data["design_preview_chain"]),
                               data["design_input_delay_s"])
    cp = data["centralized_preview"]
    assert (cp["n_front"], cp["n_rear"]) == (d.n_front, d.n_rear)
    np.testing.assert_allclose(np.array(cp["controller"]["D"]), d.ctrl.D, rtol=0, atol=1e-6)
    assert data["closed_loop_spectral_radius"] == pytest.approx(
        d.ctrl.closed_loop_spectral_radius, rel=1e-9)
