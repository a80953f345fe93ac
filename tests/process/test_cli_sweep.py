"""``fourwics sweep``: equal to ``fourwics sim``, resumable, engines agree, clean errors."""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from hil import cli
from hil.sim.sweep import ROW_KEYS

SMALL = ["--roads", "iso-C,iso-D", "--speeds", "50", "--payload-kg", "0,120", "--seeds", "0-1",
         "--controllers", "passive,4wics", "--duration", "1", "--no-figures", "--quiet"]


def sweep(out: Path, *extra: str, grid: list[str] = SMALL) -> int:
    return cli.main(["sweep", *grid, "--out", str(out), *extra])


def rows(out: Path) -> list[dict[str, Any]]:
    return json.loads((out / "sweep.json").read_text())["rows"]


def case_docs(out: Path) -> dict[str, dict[str, Any]]:
    return {p.name: json.loads(p.read_text()) for p in (out / "cases").glob("*.json")}


@pytest.mark.process
def test_a_case_is_bit_for_bit_what_sim_computes(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    sim_json = tmp_path / "sim.json"
    assert cli.main(["sim", "--scenario", "iso-D", "--speed", "70", "--duration", "2",
                     "--seed", "4", "--payload-kg", "120", "--controller", "4wics",
                     "--json", str(sim_json), "--quiet"]) == 0
    out = tmp_path / "sw"
    # two cases so the process pool (not this process) computes them
    assert sweep(out, "--workers", "2", grid=[
        "--roads", "iso-D", "--speeds", "70", "--payload-kg", "0,120", "--seeds", "4",
        "--controllers", "4wics", "--duration", "2", "--no-figures", "--quiet"]) == 0
    sim = json.loads(sim_json.read_text())
    (doc,) = [d for d in case_docs(out).values() if d["sweep_case"]["payload_kg"] == 120.0]
    for part in ("config", "calibration_version", "metrics", "events"):
        assert doc[part] == sim[part], part  # JSON floats round-trip exactly
    assert sim["config"]["payload_kg"] == 120.0
    (row,) = [r for r in rows(out) if r["payload_kg"] == 120.0]
    assert set(ROW_KEYS) <= set(row)
    assert row["road"] == "iso-D" and row["seed"] == 4 and row["controller"] == "4wics"
    for key in ("rms", "weighted_rms_driver", "max_travel_m", "dynamic_tire_load_ratio",
                "lift_off_steps"):
        assert row[key] == sim["metrics"][key], key


@pytest.mark.process
def test_pool_equals_serial_and_outputs_are_complete(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    a, b = tmp_path / "serial", tmp_path / "pool"
    assert sweep(a, "--workers", "1") == 0
    assert sweep(b, "--workers", "2", grid=[g for g in SMALL if g != "--no-figures"]) == 0
    ra, rb = rows(a), rows(b)
    assert len(ra) == 2 * 1 * 2 * 2 * 2 and ra == rb
    assert [(r["road"], r["payload_kg"], r["seed"], r["controller"]) for r in ra][:3] == [
        ("iso-C", 0.0, 0, "passive"), ("iso-C", 0.0, 0, "4wics"), ("iso-C", 0.0, 1, "passive")]
    csv_lines = (b / "sweep.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(rb) and csv_lines[0].startswith("road,speed_kmh,")
    try:  # the parquet extra (in dev): the same columns and rows as the CSV
        import pyarrow.parquet as pq
    except ImportError:
        assert not (b / "sweep.parquet").exists()
    else:
        table = pq.read_table(b / "sweep.parquet")
        assert ",".join(table.column_names) == csv_lines[0] and table.num_rows == len(rb)
    # sweep.md: median over seeds of the 4WICS / passive driver RMS ratio
    by = {(r["road"], r["payload_kg"], r["seed"], r["controller"]): r["rms"]["driver"]
          for r in rb}
    ratios = [by[("iso-D", 120.0, s, "4wics")] / by[("iso-D", 120.0, s, "passive")]
              for s in (0, 1)]
    md = (b / "sweep.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| iso-D | 50 | 120 |"))
    assert f"| {statistics.median(ratios):.3f} | [{min(ratios):.3f}, {max(ratios):.3f}]" in line
    pngs = sorted(b.glob("heatmap_vs_passive_payload_*kg.png"))
    assert [p.name for p in pngs] == ["heatmap_vs_passive_payload_0kg.png",
                                      "heatmap_vs_passive_payload_120kg.png"]
    assert pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.process
def test_rerun_skips_done_cases_and_a_partial_sweep_completes(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    out = tmp_path / "sw"
    assert sweep(out, "--workers", "2") == 0
    first, docs = rows(out), case_docs(out)
    assert len(docs) == 16
    capsys.readouterr()
    assert sweep(out, "--workers", "2") == 0
    assert "0 run, 16 already done" in capsys.readouterr().out
    # a partial sweep: three cases gone, a leftover temporary file from a killed writer
    for name in sorted(docs)[:3]:
        (out / "cases" / name).unlink()
    (out / "cases" / f".{sorted(docs)[0]}.999.tmp").write_text("{ partial")
    assert sweep(out, "--workers", "2") == 0
    assert "3 run, 13 already done" in capsys.readouterr().out
    assert rows(out) == first
    assert {k: v["metrics"] for k, v in case_docs(out).items()} == {
        k: v["metrics"] for k, v in docs.items()}


@pytest.mark.process
def test_an_interrupted_sweep_loses_nothing(tmp_path: Path) -> None:
    out = tmp_path / "sw"
    grid = ["--roads", "iso-C", "--speeds", "40,60,80,100", "--payload-kg", "0",
            "--seeds", "0-2", "--controllers", "4wics", "--duration", "2", "--no-figures"]
    cmd = [sys.executable, "-m", "hil.cli", "sweep", *grid, "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120.0
    cases = out / "cases"
    while time.monotonic() < deadline and proc.poll() is None:
        if cases.is_dir() and len(list(cases.glob("*.json"))) >= 2:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the sweep finished before it could be interrupted"
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "rerun the same command to resume" in err
    stored = len(list(cases.glob("*.json")))
    assert 2 <= stored < 12
    assert not (out / "sweep.json").exists()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{12 - stored} run, {stored} already done" in done.stdout
    ref = tmp_path / "ref"
    ref_run = subprocess.run([*cmd[:-4], "--out", str(ref), "--workers", "2"],
                             capture_output=True, text=True, timeout=300)
    assert ref_run.returncode == 0, ref_run.stderr
    assert rows(out) == rows(ref)


def _missing_distributed() -> str | None:
    """Why Dask's distributed is not here (None when it is)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return "the cluster extra (pip install 'fourwics[cluster]') is missing"
    return None


@pytest.mark.parametrize(("args", "message"), [
    (["--roads", "iso-C,iso-Q"], "unknown road 'iso-Q'"),
    (["--roads", "iso-C,iso-c"], "duplicate key"),
    (["--seeds", "1,0-2"], "duplicate key"),
    (["--speeds", ","], "empty grid"),
    (["--controllers", "passive,lqr"], "unknown controller"),
    (["--payload-kg", "-5"], ">= 0 kg"),
    (["--workers", "0"], "--workers must be >= 1"),
    (["--scheduler", "127.0.0.1:8786"], "tcp://HOST:PORT"),
    (["--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "0.5"], "cannot reach"),
])
def test_bad_input_is_one_line_before_any_work(tmp_path: Path, capsys, args: list[str],  # noqa: ANN001
                                               message: str, require) -> None:  # noqa: ANN001
    if "--scheduler-timeout" in args:
        require("dask", _missing_distributed())
    out = tmp_path / "never"
    assert cli.main(["sweep", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not out.exists()


@pytest.mark.process
def test_dask_local_cluster_equals_the_local_pool(tmp_path: Path, capsys, require) -> None:  # noqa: ANN001
    require("dask", _missing_distributed())
    import distributed
    grid = ["--roads", "iso-C,bump", "--speeds", "40", "--payload-kg", "0,100", "--seeds", "0-1",
            "--controllers", "passive,4wics", "--duration", "1", "--no-figures", "--quiet"]
    local = tmp_path / "local"
    assert sweep(local, "--workers", "2", grid=grid) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        remote = tmp_path / "dask"
        capsys.readouterr()
        assert sweep(remote, "--scheduler", cluster.scheduler_address, grid=grid) == 0
        assert "16 cases: 16 run, 0 already done, 0 failed" in capsys.readouterr().out
    assert rows(remote) == rows(local)
    assert len(rows(remote)) == 16
    assert json.loads((remote / "sweep.json").read_text())["engine"].startswith("dask tcp://")


def test_a_calibration_for_another_vehicle_is_refused_up_front(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    params = tmp_path / "heavy.json"
    params.write_text(json.dumps({"m_c_kg": 900.0}))
    out = tmp_path / "never"
    assert cli.main(["sweep", "--params", str(params), "--controllers", "passive,4wics",
                     "--out", str(out)]) == 2
    assert "designed for vehicle" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.process
def test_a_failing_case_is_reported_and_the_others_complete() -> None:
    from hil.sim.sweep import SweepCase, run_local

    good = SweepCase("iso-C", 60.0, 0.0, 0, "passive", 0.5)
    bad = SweepCase("iso-Z", 60.0, 0.0, 0, "passive", 0.5)  # bypasses the grid's checks
    done: list[SweepCase] = []
    failed: list[tuple[SweepCase, str]] = []
    run_local([good, bad], 2, lambda c, d: done.append(c),
              lambda c, e: failed.append((c, str(e))))
    assert done == [good]
    assert failed and failed[0][0] == bad and "iso-Z" in failed[0][1]
