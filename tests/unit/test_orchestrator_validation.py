"""``fourwics hil`` refuses bad input with exit code 2 before any process starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.cli import main
from hil.harness.orchestrator import pick_udp_port, resolve_run_bus


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--external", "local_xx"], "unknown node 'local_xx'"),
        (["--external", "centralized"], "not a controller node"),
        (["--duration", "-1"], "--duration must be > 0"),
        (["--duration", "0"], "--duration must be > 0"),
        (["--controller", "fuzzy"], "unknown controller"),
        (["--scenario", "moon"], "unknown scenario"),
        (["--clock", "sundial"], "unknown clock"),
        (["--bus", "nosuchiface:x"], "unknown python-can interface"),
        (["--calibration", "/nonexistent/cal.json"], "no such calibration file"),
    ],
)
def test_bad_input_exits_2_and_starts_nothing(
    tmp_path: Path, no_processes: list[str], capsys: pytest.CaptureFixture[str],
    extra: list[str], message: str,
) -> None:
    out = tmp_path / "out"
    code = main(["hil", "--out", str(out), *extra])
    assert code == 2
    assert message in capsys.readouterr().err
    assert no_processes == []
    assert not (out / "run_config.json").exists()


def test_unwritable_out_dir_exits_2_before_starting(
    tmp_path: Path, no_processes: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    code = main(["hil", "--out", str(blocker / "out"), "--clock", "lockstep"])
    assert code == 2
    err = capsys.readouterr().err
    assert "not writable" in err and str(blocker) in err
    assert no_processes == []


def test_udp_runs_get_their_own_port(tmp_path: Path) -> None:
    a = resolve_run_bus("udp_multicast:239.74.163.2")
    b = resolve_run_bus("udp_multicast:239.74.163.2")
    assert a.startswith("udp_multicast:239.74.163.2@") and a != b
    # an explicit port is kept; external nodes keep the default port so they can join
    assert resolve_run_bus("udp_multicast:239.74.163.2@45001") == "udp_multicast:239.74.163.2@45001"
    assert resolve_run_bus("udp_multicast:239.74.163.2", external=["local_fr"]).endswith("@43113")
    assert 20000 <= pick_udp_port() <= 60999
