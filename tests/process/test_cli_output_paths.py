"""Commands that write a file check its path first: an unwritable ``--json``/``--md``/
``--plots`` is exit code 2 with one line, before any work and without leaving a file."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil import cli
from hil.bench.timing import generate_log
from hil.can.bus import DEFAULT_UDP_IPV4_GROUP, udp_spec
from hil.harness.orchestrator import pick_udp_port


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("paths") / "run.mcap"
    generate_log(path, 3000)
    return path


def _blocker(tmp: Path) -> Path:
    """A regular file: nothing can be written below it (also not as root)."""
    b = tmp / "a_file"
    b.write_text("x")
    return b


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.mark.parametrize("option", ["--json", "--md", "--plots"])
def test_analyze_unwritable_output(log: Path, tmp_path: Path, option: str,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    target = _blocker(tmp_path) / "sub" / "out"
    before = _tree(tmp_path)
    code = cli.main(["analyze", str(log), option, str(target)])
    err = capsys.readouterr()
    assert code == 2
    assert len(err.err.strip().splitlines()) == 1 and option in err.err
    assert err.out == ""  # refused before the analysis printed anything
    assert _tree(tmp_path) == before


def test_analyze_accepts_a_run_folder(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["analyze", str(log.parent)]) == 0
    assert "3000 frames" in capsys.readouterr().out


def test_analyze_folder_without_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["analyze", str(tmp_path)]) == 2
    assert "without a run.mcap" in capsys.readouterr().err


def test_bench_unwritable_json_before_the_work(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    t0 = time.monotonic()
    code = cli.main(["bench", "--json", str(_blocker(tmp_path) / "b.json")])
    assert code == 2 and time.monotonic() - t0 < 2.0  # the benchmark takes minutes
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_sim_unwritable_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["sim", "--json", str(_blocker(tmp_path) / "s.json")]) == 2
    assert "--json" in capsys.readouterr().err


@pytest.mark.process
def test_loadgen_unwritable_json_sends_nothing(tmp_path: Path) -> None:
    bus = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "hil.cli", "loadgen", "--bus", bus,
                          "--duration", "30", "--json", str(_blocker(tmp_path) / "l.json")],
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 2, res.stderr
    assert time.monotonic() - t0 < 20  # not after 30 s of sending
    assert res.stderr.strip().splitlines() == [res.stderr.strip()] and "--json" in res.stderr


@pytest.mark.process
def test_bench_hil_unwritable_json(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-m", "hil.cli", "bench-hil", "--json",
                          str(_blocker(tmp_path) / "h.json")],
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 2
    assert res.stderr.startswith("fourwics bench-hil: error: --json") and res.stdout == ""
