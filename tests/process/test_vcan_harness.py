"""Unit tests of the vcan VM harness (hil/vm) that need neither vcan nor a VM.

The VM itself is replaced by small fake ``vng`` scripts, so marker handling, exit codes
and the timeout are checked in a second or two.
"""

from __future__ import annotations

import os
import shlex
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.vm import collect_plugin, prereqs, probe, runner
from hil.vm.__main__ import parse_args
from hil.vm.pytest_support import require_vcan


def make_netdev(root: Path, name: str, dev_type: int, flags: int) -> None:
    dev = root / name
    dev.mkdir(parents=True)
    (dev / "type").write_text(f"{dev_type}\n")
    (dev / "flags").write_text(f"{flags:#06x}\n")


def test_vcan_available_reads_type_and_up_flag(tmp_path: Path) -> None:
    make_netdev(tmp_path, "vcan0", 280, 0x00C1)  # CAN, up
    make_netdev(tmp_path, "vcan1", 280, 0x0080)  # CAN, down
    make_netdev(tmp_path, "eth0", 1, 0x1003)  # Ethernet, up
    assert probe.vcan_available("vcan0", tmp_path)
    assert not probe.vcan_available("vcan1", tmp_path)
    assert not probe.vcan_available("eth0", tmp_path)
    assert not probe.vcan_available("vcan7", tmp_path)
    make_netdev(tmp_path, "can3", 280, 0x0001)
    assert probe.vcan_interfaces(tmp_path) == ["can3", "vcan0"]


def test_in_vm_and_allow_flags_follow_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(probe.IN_VM_ENV, "1")
    monkeypatch.setenv(probe.ALLOW_NO_VCAN_ENV, "0")
    assert probe.in_vm()
    assert not probe.allow_no_vcan()
    monkeypatch.delenv(probe.IN_VM_ENV)
    assert not probe.in_vm()


def test_require_vcan_fails_without_interface_unless_allowed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(probe.ALLOW_NO_VCAN_ENV, raising=False)
    with pytest.raises(pytest.fail.Exception, match="no-such-can9"):
        require_vcan("no-such-can9")
    monkeypatch.setenv(probe.ALLOW_NO_VCAN_ENV, "1")
    with pytest.raises(pytest.skip.Exception):
        require_vcan("no-such-can9")


def fake_kernel(boot: Path, modules: Path, release: str, with_vcan: bool) -> None:
    boot.mkdir(exist_ok=True)
    (boot / f"vmlinuz-{release}").write_bytes(b"kernel")
    can_dir = modules / release / "kernel" / "drivers" / "net" / "can"
    can_dir.mkdir(parents=True)
    if with_vcan:
        (can_dir / "vcan.ko.xz").write_bytes(b"module")


def test_find_vcan_kernel_picks_newest_release_with_vcan(tmp_path: Path) -> None:
    boot, modules = tmp_path / "boot", tmp_path / "modules"
    boot.mkdir()
    assert prereqs.find_vcan_kernel(boot, modules) is None
    fake_kernel(boot, modules, "6.1.0-9-amd64", with_vcan=True)
    fake_kernel(boot, modules, "6.1.0-58-amd64", with_vcan=True)
    fake_kernel(boot, modules, "6.9.0-1-amd64", with_vcan=False)
    kernel = prereqs.find_vcan_kernel(boot, modules)
    assert kernel is not None
    assert kernel.release == "6.1.0-58-amd64"  # natural order: 58 > 9
    assert kernel.image == boot / "vmlinuz-6.1.0-58-amd64"


def test_parse_args_passes_unknown_and_tail_to_pytest() -> None:
    mode, config, pytest_args = parse_args(
        ["--mode", "vm", "-k", "smoke", "--vm-memory", "3G", "--vcan-count", "2", "--", "-x"]
    )
    assert mode == "vm"
    assert config.memory == "3G"
    assert config.vcan_count == 2
    assert pytest_args == ["-k", "smoke", "-x"]
    with pytest.raises(ValueError, match="cpus"):
        parse_args(["--vm-cpus", "0"])


def test_guest_spec_round_trips_awkward_arguments(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FOURWICS_EXAMPLE", "a b")
    monkeypatch.setenv("UNRELATED_SECRET_LIKE", "x")
    args = ["-k", "smoke and not 'slow'", "--ignore=tests/test_x.py", ""]
    runner.write_guest_spec(tmp_path, args)
    assert (tmp_path / "pytest-args").read_bytes().split(b"\0")[:-1] == [a.encode() for a in args]
    env = dict(
        item.decode().split("=", 1) for item in (tmp_path / "env").read_bytes().split(b"\0")[:-1]
    )
    assert env["FOURWICS_EXAMPLE"] == "a b"
    assert env[probe.IN_VM_ENV] == "1"
    assert "UNRELATED_SECRET_LIKE" not in env


def test_vng_command_is_short_and_selects_accelerator(tmp_path: Path) -> None:
    kernel = prereqs.Kernel(Path("/boot/vmlinuz-x"), "x")
    tcg = runner.vng_command(Path("/v/vng"), kernel, runner.VmConfig(), tmp_path)
    kvm = runner.vng_command(
        Path("/v/vng"), kernel, runner.VmConfig(accel="kvm", writable_repo=True), tmp_path
    )
    assert "--disable-kvm" in tcg and "--disable-kvm" not in kvm
    assert tcg[tcg.index("--overlay-rwdir") + 1] == str(runner.REPO_DIR)
    assert kvm[kvm.index("--rwdir") + 1] == str(runner.REPO_DIR)
    exec_line = tcg[tcg.index("--exec") + 1]
    # virtme puts --exec on the kernel command line (2048 bytes incl. its own options).
    assert len(exec_line) < 400
    assert shlex.split(exec_line)[-1] == str(tmp_path)


def fake_vng(tmp_path: Path, body: str) -> Path:
    script = tmp_path / "vng"
    script.write_text("#!/bin/sh\n" + body + "\n")
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return script


def run_fake(tmp_path: Path, body: str, timeout_s: float = 30.0) -> runner.RunResult:
    kernel = prereqs.Kernel(Path("/boot/vmlinuz-x"), "x")
    config = runner.VmConfig(timeout_s=timeout_s)
    return runner.boot_and_run(fake_vng(tmp_path, body), kernel, config, tmp_path, time.monotonic())


def test_guest_exit_code_passes_through(tmp_path: Path) -> None:
    result = run_fake(tmp_path, "echo 'FOURWICS_VM_GUEST_UP uptime_s=1.0'; exit 3")
    assert result.exit_code == 3
    assert result.boot_s is not None and result.boot_s >= 0.0


def test_vm_that_never_reaches_guest_is_an_error(tmp_path: Path) -> None:
    result = run_fake(tmp_path, "echo 'qemu: could not load kernel' >&2; exit 0")
    assert result.exit_code == runner.EXIT_VM_START
    assert result.boot_s is None


def test_vm_timeout_kills_the_run(tmp_path: Path) -> None:
    pid_file = tmp_path / "pid"
    start = time.monotonic()
    result = run_fake(tmp_path, f"echo $$ > {pid_file}; exec sleep 60", timeout_s=1.0)
    assert result.exit_code == runner.EXIT_TIMEOUT
    assert time.monotonic() - start < 20.0
    pid = int(pid_file.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_missing_kernel_is_a_prerequisite_error(tmp_path: Path) -> None:
    config = runner.VmConfig(kernel=tmp_path / "vmlinuz-missing", install=False, preselect=False)
    result = runner.run_in_vm(config, [])
    assert result.exit_code == runner.EXIT_PREREQUISITES


def test_collect_plugin_records_and_restricts_modules(tmp_path: Path) -> None:
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    vcan: x\n")
    (tmp_path / "test_a.py").write_text(
        "import pytest\n\n@pytest.mark.vcan\ndef test_a():\n    pass\n"
    )
    # Importing this module fails: in restrict mode it must not even be imported.
    (tmp_path / "test_b.py").write_text("raise ImportError('must not be imported')\n")
    (tmp_path / "test_c.py").write_text("def test_c():\n    pass\n")
    out = tmp_path / "selected.txt"
    base = [sys.executable, "-m", "pytest", "-p", "hil.vm.collect_plugin", "-p", "no:cacheprovider"]
    env = dict(os.environ, PYTHONPATH=str(runner.REPO_DIR))
    (tmp_path / "test_b.py").rename(tmp_path / "b_hidden.py")
    record = subprocess.run(
        [*base, "-m", "vcan", "--collect-only", "-q"],
        cwd=tmp_path,
        env={**env, collect_plugin.OUTPUT_ENV: str(out)},
        capture_output=True,
        check=False,
    )
    assert record.returncode == 0, record.stdout
    assert collect_plugin.read_paths(out) == {(tmp_path / "test_a.py").resolve()}
    (tmp_path / "b_hidden.py").rename(tmp_path / "test_b.py")
    restricted = subprocess.run(
        [*base, "-m", "vcan", "-q"],
        cwd=tmp_path,
        env={**env, collect_plugin.ALLOW_ENV: str(out)},
        capture_output=True,
        text=True,
        check=False,
    )
    assert restricted.returncode == 0, restricted.stdout
    assert "1 passed" in restricted.stdout
    assert "deselected" not in restricted.stdout  # test_c.py was not even collected
