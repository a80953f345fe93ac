"""Online redesign benchmark (paper Sect. 4.3): one portable solver for both architectures,
flop counts, CPython times (each layer on its own and the locals in four processes) and
MicroPython times; MicroPython computes the same controllers as CPython."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hil.bench.online import (
    masses,
    problems,
    run_online_bench,
    time_rounds_cpython,
    time_rounds_micropython,
)
from hil.cli import main as fourwics

pytestmark = [pytest.mark.process]


def test_online_bench_reports_each_architecture() -> None:
    o = run_online_bench(3, parallel=True, micropython_rounds=0)
    for arch in ("4wics", "centralized"):
        a = o["architectures"][arch]
        assert a["solver"].startswith("firmware_py.riccati")
        assert a["micropython_us"] is None  # skipped here, measured below
    fl = o["flops"]
    assert fl["sequential"] == fl["center"] + sum(fl["local"].values())
    assert fl["parallel"] == fl["center"] + max(fl["local"].values())
    assert 0.0 < fl["ratio_parallel"] < fl["ratio_sequential"] < 1.0
    c = o["cpython"]
    assert c["ratio_parallel"] == pytest.approx(
        (c["center_us"] + max(c["local_us"].values())) / c["centralized_us"])
    assert c["sequential_us"] >= c["parallel_us"] > c["center_us"] > 0.0
    assert o["ratios"]["cpython"]["parallel_4proc"] > 0.0
    assert o["environment"]["cpu_count"] >= 1
    assert o["targets"]["micropython_parallel_at_most_0.294"] is None
    assert o["paper"]["4wics_s"] == 1.163 and o["paper"]["traditional_s"] == 3.954


def test_bench_online_cli_writes_the_json(tmp_path: Path) -> None:
    out = tmp_path / "online.json"
    assert fourwics(["bench", "--online", "--rounds", "1", "--micropython-rounds", "0",
                     "--no-parallel", "--json", str(out)]) == 0
    o = json.loads(out.read_text())["online"]
    assert o["rounds"] == 1 and o["micropython"] is None
    assert set(o["architectures"]) == {"4wics", "centralized"}


def test_bench_online_refuses_bad_rounds() -> None:
    assert fourwics(["bench", "--online", "--micropython-rounds", "-1"]) == 2


def test_rounds_under_micropython_equal_cpython(tmp_path: Path, require) -> None:  # noqa: ANN001
    from hil.deploy.micropython import ensure_micropython

    try:
        ensure_micropython()
    except RuntimeError as exc:
        require("micropython", f"MicroPython (npm package) not available here: {exc}")
    probs = problems(emit=True)
    m = masses(6)[1]  # 17 % above the design mass: the front's level search moves
    rows, impl = time_rounds_micropython(probs, [m], tmp_path)
    assert "MicroPython v1.27" in impl
    (row,) = rows
    (ref,) = time_rounds_cpython(probs, [m])
    assert row["centralized"][1] == ref["centralized"][1]  # same arithmetic, same count
    assert [x[1] for x in row["locals"]] == [x[1] for x in ref["locals"]]
    assert row["locals"][0][2] > 2  # the level search took more than the two checks

    from design import rounds

    state = {"gamma_index": probs["gamma_index"][0]}
    fr = rounds.local_round(probs["local"][0], m * probs["center"]["mass_fractions"][0], state)
    cen = rounds.centralized_round(probs["centralized"], m)
    for got, want in ((row["local_0"], [fr[k] for k in "ABCD"]),
                      (row["centralized_abcd"], [cen[k] for k in "ABCD"])):
        for g, w in zip(got, want, strict=True):
            g, w = np.array(g), np.array(w)
            assert np.abs(g - w).max() <= 1e-8 * np.abs(w).max()
    assert row["centralized"][0] > row["locals"][0][0] > 0  # microseconds
