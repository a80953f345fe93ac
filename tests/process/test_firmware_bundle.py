"""A firmware bundle runs with only python-can, msgpack and cantools, in place of the node.

Builds ``local_fr.pyz``, installs just those three packages in a fresh venv (no system
site-packages, from the configured local package index), runs the bundle as the
``--external local_fr`` of a lockstep HIL run and compares its ``LocalCmd_FR`` frames
byte for byte with a normal run's. Also: the bundle refuses (exit 2, one line) a second
sender of its IDs on the bus. About 90 s here.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from firmware_py.comm.codec import get_database
from firmware_py.comm.keys import development_keys
from hil.can.bus import DEFAULT_UDP_IPV4_GROUP, udp_spec
from hil.deploy.build import build_bundle
from hil.harness.orchestrator import pick_udp_port
from hil.mcap_log import iter_frames

pytestmark = [pytest.mark.process, pytest.mark.slow]

FOURWICS = [sys.executable, "-m", "hil.cli"]
RUNTIME = ("python-can", "msgpack", "cantools")
HEAVY = ("numpy", "scipy", "control", "matplotlib", "mcap")


@pytest.fixture(scope="module")
def lean_python(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A venv's python with only the bundle's three runtime packages (and their deps)."""
    venv = tmp_path_factory.mktemp("lean") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    pip = subprocess.run([str(venv / "bin" / "pip"), "install", "-q", *RUNTIME],
                         capture_output=True, text=True, timeout=180)
    assert pip.returncode == 0, pip.stderr[-2000:]
    py = str(venv / "bin" / "python")
    probe = ";".join(f"__import__('importlib.util').util.find_spec('{m}') and print('{m}')"
                     for m in HEAVY)
    found = subprocess.run([py, "-c", probe], capture_output=True, text=True, timeout=60)
    assert found.stdout.strip() == "", f"the lean venv has {found.stdout.split()}"
    return py


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_bundle("local_fr", tmp_path_factory.mktemp("bundle"),
                        keys=development_keys()).path


def _cmd_frames(mcap: Path, message: str) -> list[bytes]:
    fid = get_database().spec(message).frame_id
    return [f.data for f in iter_frames(mcap) if f.arbitration_id == fid]


def _hil(out: Path, bus: str, *extra: str) -> None:
    res = subprocess.run([*FOURWICS, "hil", "--clock", "lockstep", "--duration", "2",
                          "--scenario", "bump", "--bus", bus, "--out", str(out), "--no-plots",
                          "--no-offline", "--quiet", "--development-keys", *extra],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]


def _start(py: str, bundle: Path, bus: str, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([py, "-I", str(bundle), "--bus", bus, "--clock", "lockstep"],
                            cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def test_bundle_in_place_of_local_fr_gives_identical_commands(
        tmp_path: Path, lean_python: str, bundle: Path) -> None:
    bus = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
    normal = tmp_path / "normal"
    _hil(normal, bus)
    ext = _start(lean_python, bundle, bus, tmp_path)
    try:
        time.sleep(1.5)  # its startup listen (1 s) is over before the run starts
        assert ext.poll() is None, ext.communicate()[1]
        # a second copy hears the first one's status frames and refuses to start
        twin = subprocess.run([lean_python, "-I", str(bundle), "--bus", bus, "--clock",
                               "lockstep"], capture_output=True, text=True, timeout=30)
        assert twin.returncode == 2
        assert len(twin.stderr.strip().splitlines()) == 1
        assert "another node already sends Status_LOCAL_FR" in twin.stderr
        bundled = tmp_path / "bundled"
        _hil(bundled, bus, "--external", "local_fr")
    finally:
        ext.send_signal(signal.SIGTERM)
        _, err = ext.communicate(timeout=20)
    assert ext.returncode == 0, err
    a = _cmd_frames(normal / "run.mcap", "LocalCmd_FR")
    b = _cmd_frames(bundled / "run.mcap", "LocalCmd_FR")
    assert len(a) == 100  # 2 s of 20 ms cycles
    assert b == a
    # the other corners ran as normal nodes in both runs: identical too
    assert _cmd_frames(bundled / "run.mcap", "LocalCmd_RL") == _cmd_frames(
        normal / "run.mcap", "LocalCmd_RL")


def test_bundle_help_and_manifest_in_the_lean_venv(lean_python: str, bundle: Path,
                                                   tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    h = subprocess.run([lean_python, "-I", str(bundle), "--help"], capture_output=True,
                       text=True, timeout=60, cwd=tmp_path, env=env)
    assert h.returncode == 0 and "--clock {realtime,lockstep}" in h.stdout
    m = subprocess.run([lean_python, "-I", str(bundle), "--manifest"], capture_output=True,
                       text=True, timeout=60, cwd=tmp_path, env=env)
    assert m.returncode == 0, m.stderr
    assert '"calibration"' in m.stdout and '"git_commit"' in m.stdout
