"""Measured CSV profiles and the road factory's error handling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from plant_sim.params import PAPER
from plant_sim.roads import Road, make_road, read_profile_csv


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "profile.csv"
    p.write_text(text)
    return p


def _good(tmp_path: Path, length_m: float = 50.0) -> Path:
    d = np.arange(0.0, length_m + 1e-9, 0.5)
    lines = ["distance_m,left_m,right_m"] + [f"{x},{0.01 * x},{-0.02 * x}" for x in d]
    return _write(tmp_path, "\n".join(lines) + "\n")


def test_csv_profile_interpolated_and_rear_delayed(tmp_path: Path) -> None:
    p = _good(tmp_path)
    road = make_road(f"csv:{p}", speed_kmh=36.0, duration_s=3.0)
    assert isinstance(road, Road)
    v = 10.0
    t = np.array([0.0, 0.55, 1.234])
    z = road.heights(t)
    x_front = PAPER.wheelbase_m + v * t  # rear axle starts at the first distance
    np.testing.assert_allclose(z[:, 1], 0.01 * x_front, atol=1e-12)  # FL on left track
    np.testing.assert_allclose(z[:, 0], -0.02 * x_front, atol=1e-12)  # FR on right track
    np.testing.assert_allclose(z[:, 3], 0.01 * (x_front - PAPER.wheelbase_m), atol=1e-12)
    np.testing.assert_allclose(road.heights_rate(t)[:, 1], 0.01 * v, atol=1e-12)
    s = road.sample(0.01, 300)
    assert s.z_m.shape == (300, 4) and np.all(s.y_m == 0.0)


def test_csv_optional_lateral_columns(tmp_path: Path) -> None:
    p = _write(tmp_path, "right_m,distance_m,left_m,lateral_left_m,lateral_right_m\n"
                         "0,0,0,0,0\n0,100,0,0.1,0.2\n")
    road = make_road(f"csv:{p}", speed_kmh=36.0, duration_s=1.0)
    y = road.lateral(np.array([0.0]))
    x = PAPER.wheelbase_m
    np.testing.assert_allclose(y[0], [0.002 * x, 0.001 * x, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("distance_m,left_m\n0,0\n1,0\n", "missing column"),
        ("", "empty"),
        ("distance_m,left_m,right_m\n0,0,0\n1,abc,0\n", "line 3.*left_m.*not a number"),
        ("distance_m,left_m,right_m\n0,0,0\n1,nan,0\n", "not finite"),
        ("distance_m,left_m,right_m\n0,0,0\n1,0,inf\n", "not finite"),
        ("distance_m,left_m,right_m\n0,0,0\n2,0,0\n2,0,0\n", "strictly increasing"),
        ("distance_m,left_m,right_m\n0,0,0\n2,0,0\n1,0,0\n", "strictly increasing"),
        ("distance_m,left_m,right_m\n0,0,0\n", "at least 2"),
        ("distance_m,left_m,right_m\n0,0,0\n1,0\n", "not a number"),
    ],
)
def test_csv_errors(tmp_path: Path, text: str, match: str) -> None:
    p = _write(tmp_path, text)
    with pytest.raises(ValueError, match=match):
        read_profile_csv(p)


def test_csv_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not found"):
        make_road(f"csv:{tmp_path / 'nope.csv'}", duration_s=1.0)


def test_csv_too_short_says_what_is_needed(tmp_path: Path) -> None:
    p = _good(tmp_path, length_m=20.0)
    # 2 s at 36 km/h = 20 m plus the wheelbase 2.814 m: needs 22.814 m
    with pytest.raises(ValueError, match=r"20\.000 m long.*needs 22\.814 m"):
        make_road(f"csv:{p}", speed_kmh=36.0, duration_s=2.0)
    road = make_road(f"csv:{p}", speed_kmh=36.0, duration_s=1.5)
    with pytest.raises(ValueError, match="beyond the profile"):
        road.heights(np.array([2.0]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"scenario": "gravel"}, "unknown road scenario"),
        ({"scenario": "iso-Z"}, "unknown road scenario"),
        ({"scenario": "c-road", "speed_kmh": 0.0}, "speed must be > 0"),
        ({"scenario": "bump", "speed_kmh": -5.0}, "speed must be > 0"),
        ({"scenario": "bump", "duration_s": -1.0}, "duration must be >= 0"),
        ({"scenario": "csv:"}, "needs a file path"),
        ({"scenario": "c-road", "generator": "magic"}, "generator"),
    ],
)
def test_factory_errors(kwargs: dict, match: str) -> None:
    args = {"duration_s": 1.0, **kwargs}
    with pytest.raises(ValueError, match=match):
        make_road(**args)


def test_factory_scenarios_and_defaults() -> None:
    assert make_road("c-road", duration_s=1.0).speed_m_s == pytest.approx(60 / 3.6)
    assert make_road("bump", duration_s=1.0).speed_m_s == pytest.approx(30 / 3.6)
    a = make_road("iso-a", duration_s=1.0).sample(1e-3, 1000).z_m.std()
    h = make_road("iso-H", duration_s=1.0).sample(1e-3, 1000).z_m.std()
    assert h / a == pytest.approx(2**7, rel=1e-6)  # same seed, amplitude x 2 per class
    assert make_road("iso-B", duration_s=1.0).name == "iso-B"
