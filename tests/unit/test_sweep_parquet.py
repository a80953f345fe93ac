"""sweep.parquet holds the CSV's columns and values (when pyarrow is installed)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pytest

from hil.reports.sweep import WHEELS, csv_columns, write_csv, write_parquet


def _row(road: str, seed: int, controller: str, k: float) -> dict[str, Any]:
    return {"road": road, "speed_kmh": 60.0, "payload_kg": 150.0, "seed": seed,
            "controller": controller, "duration_s": 20.0,
            "rms": {"driver": 0.5 * k, "heave": 0.6 * k, "pitch": 0.4, "roll": 0.3,
                    "lateral": 0.01, "yaw": 0.002},
            "weighted_rms_driver": 0.45 * k, "max_travel_m": 0.05,
            "dynamic_tire_load_ratio": {w: 0.1 * (i + 1) for i, w in enumerate(WHEELS)},
            "lift_off_steps": [3, 0, 12, 1], "bump_stop_steps": [0, 0, 1, 0]}


def test_parquet_has_the_csv_columns_and_values(tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    rows = [_row("iso-C", s, c, 1.0 + 0.1 * s) for s in range(3) for c in ("passive", "4wics")]
    write_csv(tmp_path / "sweep.csv", rows)
    assert write_parquet(tmp_path / "sweep.parquet", rows)
    table = pq.read_table(tmp_path / "sweep.parquet")
    assert table.column_names == csv_columns()
    with open(tmp_path / "sweep.csv", newline="") as f:
        lines = list(csv.reader(f))
    assert lines[0] == table.column_names
    got = table.to_pylist()
    assert len(got) == len(lines) - 1 == len(rows)
    for line, rec in zip(lines[1:], got, strict=True):
        assert line == [str(rec[c]) for c in table.column_names]
    assert table.schema.field("seed").type == "int64"
    assert table.schema.field("rms_driver").type == "double"


def test_no_rows_is_an_empty_table(tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    assert write_parquet(tmp_path / "empty.parquet", [])
    assert pq.read_table(tmp_path / "empty.parquet").column_names == csv_columns()
