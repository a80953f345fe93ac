"""Run ``pytest -m vcan`` on real SocketCAN: directly on the host, or inside a virtme-ng VM.

The VM boots a distribution kernel that ships ``vcan.ko`` on the host's own root file
system (read-only, with tmpfs overlays), so the guest sees the same repo, venv and
can-utils at the same paths. QEMU runs under TCG by default because KVM hangs on the
project's machines; timing inside the guest is therefore emulated and slow.
"""

from __future__ import annotations

import collections
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Literal

from hil.vm import collect_plugin, prereqs, probe

REPO_DIR = Path(__file__).resolve().parents[2]
GUEST_SCRIPT = Path(__file__).resolve().with_name("guest.sh")

GUEST_UP_MARKER = b"FOURWICS_VM_GUEST_UP"
GUEST_VCAN_MARKER = b"FOURWICS_VM_VCAN_READY"

# Exit codes of the harness itself; pytest's own codes (0-5) pass through unchanged.
EXIT_PREREQUISITES = 97  # something missing that could not be installed
EXIT_VM_START = 98  # the VM never reached the guest script
EXIT_TIMEOUT = 99  # the whole VM run exceeded the timeout
EXIT_GUEST_VCAN = 96  # guest.sh could not load vcan or create the interfaces

# Host environment variables forwarded into the guest (virtme passes almost none).
_FORWARDED_ENV_PREFIXES = ("FOURWICS_", "PYTEST_", "HYPOTHESIS_")
_FORWARDED_ENV_NAMES = ("CI", "PYTHONHASHSEED", "TZ")

Mode = Literal["auto", "host", "vm"]
Accel = Literal["tcg", "kvm"]
Logger = Callable[[str], None]


def log(message: str) -> None:
    """Harness status line on stderr (pytest's own output goes to stdout)."""
    sys.stderr.write(f"[vcan-vm] {message}\n")
    sys.stderr.flush()


@dataclass(frozen=True)
class VmConfig:
    """How to start the VM and what to run in it.

    cpus: guest vCPUs. memory: QEMU ``-m`` size string (e.g. ``"2G"``).
    timeout_s: wall-clock limit for the whole VM run, boot included, in seconds.
    accel: ``"tcg"`` (emulation, safe default) or ``"kvm"``.
    vcan_count: interfaces ``vcan0`` .. ``vcan<N-1>`` created before the tests.
    kernel: kernel image to boot; None picks the newest /boot/vmlinuz-* with vcan.ko.
    writable_repo: let the guest write to the host repo (default: writes land in a
    throw-away overlay). install: apt-get/pip install missing prerequisites.
    preselect: collect on the host first and let the guest skip files without vcan tests.
    cached_python: export the python install and venv again and mount them with the 9p
    page cache in the guest (faster imports).
    extra_vng_args: passed to ``vng`` as they are.
    """

    cpus: int = 2
    memory: str = "2G"
    timeout_s: float = 1200.0
    accel: Accel = "tcg"
    vcan_count: int = 6
    kernel: Path | None = None
    writable_repo: bool = False
    install: bool = True
    preselect: bool = True
    cached_python: bool = True
    extra_vng_args: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if self.cpus < 1:
            raise ValueError(f"cpus must be >= 1, got {self.cpus}")
        if self.timeout_s <= 0:
            raise ValueError(f"timeout_s must be > 0, got {self.timeout_s}")
        if not 1 <= self.vcan_count <= 64:
            raise ValueError(f"vcan_count must be 1..64, got {self.vcan_count}")
        if self.accel not in ("tcg", "kvm"):
            raise ValueError(f"accel must be 'tcg' or 'kvm', got {self.accel!r}")


@dataclass(frozen=True)
class RunResult:
    """Outcome of one harness run. boot_s: host seconds until the guest script started."""

    mode: Literal["host", "vm"]
    exit_code: int
    total_s: float
    boot_s: float | None = None


def interface_names(count: int) -> list[str]:
    """``["vcan0", ..., "vcan<count-1>"]``."""
    return [f"vcan{i}" for i in range(count)]


def _quiet(cmd: Sequence[str]) -> bool:
    result = subprocess.run(list(cmd), stdin=subprocess.DEVNULL, capture_output=True, check=False)
    return result.returncode == 0


def prepare_host_vcan(count: int, logger: Logger = log) -> bool:
    """True when the host can run the tests itself: vcan0 is up, or can be created now.

    Creates missing ``vcan<i>`` interfaces when root and ``modprobe vcan`` works; never
    raises, because a host without SocketCAN is the normal case (the VM is the fallback).
    """
    if probe.vcan_available("vcan0"):
        logger("host already has vcan0 up: running the tests directly on the host")
        return True
    if os.geteuid() != 0 or shutil.which("modprobe") is None or shutil.which("ip") is None:
        return False
    if not _quiet(["modprobe", "vcan"]):
        return False
    for name in interface_names(count):
        if not probe.is_can_interface(name) and not _quiet(
            ["ip", "link", "add", "dev", name, "type", "vcan"]
        ):
            return False
        # mtu 72: CAN FD (the DBC's frames longer than 8 bytes)
        if not _quiet(["ip", "link", "set", name, "mtu", "72"]):
            return False
        if not _quiet(["ip", "link", "set", "up", name]):
            return False
    logger(f"loaded vcan on the host, {count} interface(s) up: running directly on the host")
    return probe.vcan_available("vcan0")


def run_on_host(pytest_args: Sequence[str], python: str = sys.executable) -> RunResult:
    """Run ``pytest -m vcan`` in the repo with the host's vcan; returns pytest's code."""
    start = time.monotonic()
    cmd = [python, "-m", "pytest", "-m", "vcan", *pytest_args]
    log("running: " + shlex.join(cmd))
    code = subprocess.run(cmd, cwd=REPO_DIR, stdin=subprocess.DEVNULL, check=False).returncode
    return RunResult(mode="host", exit_code=code, total_s=time.monotonic() - start)


def guest_environment(environ: dict[str, str] | None = None) -> dict[str, str]:
    """Host variables to forward into the guest, plus ``FOURWICS_IN_VM=1``."""
    source = os.environ if environ is None else environ
    env = {
        k: v
        for k, v in source.items()
        if k.startswith(_FORWARDED_ENV_PREFIXES) or k in _FORWARDED_ENV_NAMES
    }
    env[probe.IN_VM_ENV] = "1"
    return env


def python_dirs() -> list[Path]:
    """Directories of the running python (base install and venv) to export cached."""
    dirs = []
    for prefix in (sys.base_prefix, sys.prefix):
        path = Path(prefix).resolve()
        if path.is_dir() and path != Path("/") and path not in dirs:
            dirs.append(path)
    # A venv nested in the base install (or the reverse) needs one export only.
    return [d for d in dirs if not any(o != d and d.is_relative_to(o) for o in dirs)]


def write_guest_spec(
    spec_dir: Path,
    pytest_args: Sequence[str],
    fast_dirs: Sequence[Path] = (),
    extra_env: dict[str, str] | None = None,
) -> None:
    """Write the guest's environment, pytest arguments and cached dirs for guest.sh.

    Every file is NUL-separated so any argument survives unchanged.
    """
    (spec_dir / "fast-dirs").write_bytes(b"".join(str(d).encode() + b"\0" for d in fast_dirs))
    env = {**guest_environment(), **(extra_env or {})}
    (spec_dir / "env").write_bytes(b"".join(f"{k}={v}".encode() + b"\0" for k, v in env.items()))
    (spec_dir / "pytest-args").write_bytes(b"".join(a.encode() + b"\0" for a in pytest_args))


def guest_command(config: VmConfig, spec_dir: Path, python: str = sys.executable) -> str:
    """Shell command line the guest runs (``vng --exec``); short, the kernel limits it."""
    return shlex.join(["bash", str(GUEST_SCRIPT), python, str(config.vcan_count), str(spec_dir)])


def preselect(pytest_args: Sequence[str], python: str = sys.executable) -> set[Path] | None:
    """Collect ``-m vcan`` on the host: the test modules that hold a selected test.

    Returns an empty set when nothing is selected (pytest would exit 5: no need to boot),
    and None when host collection fails (the guest then collects everything itself).
    """
    with tempfile.TemporaryDirectory(prefix="fourwics-collect-") as tmp:
        out = Path(tmp) / "selected.txt"
        cmd = [
            python,
            "-m",
            "pytest",
            "-p",
            "hil.vm.collect_plugin",
            "-p",
            "no:cacheprovider",
            "-m",
            "vcan",
            "--collect-only",
            "-q",
            *pytest_args,
        ]
        env = dict(os.environ, **{collect_plugin.OUTPUT_ENV: str(out)})
        result = subprocess.run(
            cmd, cwd=REPO_DIR, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True
        )
        if result.returncode == 5:
            return set()
        if result.returncode != 0 or not out.is_file():
            log(f"host pre-collection failed (exit {result.returncode}); guest collects all")
            return None
        return collect_plugin.read_paths(out)


def vng_command(vng: Path, kernel: prereqs.Kernel, config: VmConfig, spec_dir: Path) -> list[str]:
    """Full ``vng`` command line that boots ``kernel`` and runs the vcan tests."""
    cmd = [
        str(vng),
        "--run",
        str(kernel.image),
        "--user",
        "root",  # modprobe and ip link need root in the guest whoever runs the host side
        "--cpus",
        str(config.cpus),
        "--memory",
        config.memory,
        "--cwd",
        str(REPO_DIR),
        # The guest root is the host's, read-only: give the repo and HOME tmpfs overlays so
        # pytest's cache, .pyc files and tools writing to ~ work without touching the host.
        "--rwdir" if config.writable_repo else "--overlay-rwdir",
        str(REPO_DIR),
    ]
    home = Path(os.environ.get("HOME") or "/root")
    if home.is_dir() and home != Path("/") and home != REPO_DIR:
        cmd += ["--overlay-rwdir", str(home)]
    if config.cached_python:
        for path in python_dirs():
            cmd += ["--rodir", str(path)]
    if config.accel == "tcg":
        cmd.append("--disable-kvm")
    cmd += list(config.extra_vng_args)
    cmd += ["--exec", guest_command(config, spec_dir)]
    return cmd


class _OutputPump(threading.Thread):
    """Copies the VM's console to our stdout line by line and notes the guest markers."""

    def __init__(self, stream: IO[bytes], start: float) -> None:
        super().__init__(daemon=True)
        self._stream = stream
        self._start = start
        self.guest_up_s: float | None = None
        self.guest_uptime_text = ""
        self.vcan_ready_s: float | None = None
        self.last_line_s: float | None = None
        self.tail: collections.deque[str] = collections.deque(maxlen=25)

    def run(self) -> None:
        out = sys.stdout.buffer
        for line in iter(self._stream.readline, b""):
            now = time.monotonic() - self._start
            if GUEST_UP_MARKER in line and self.guest_up_s is None:
                self.guest_up_s = now
                self.guest_uptime_text = line.decode(errors="replace").strip()
            elif GUEST_VCAN_MARKER in line and self.vcan_ready_s is None:
                self.vcan_ready_s = now
            self.last_line_s = now
            self.tail.append(line.decode(errors="replace").rstrip())
            out.write(line)
            out.flush()


def _stop(proc: subprocess.Popen[bytes]) -> None:
    # vng execs qemu in the process group we created for it: end that group only.
    for sig, wait_s in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def run_in_vm(config: VmConfig, pytest_args: Sequence[str]) -> RunResult:
    """Boot the VM, run the vcan tests inside, stream output; returns pytest's exit code.

    Harness failures return EXIT_PREREQUISITES, EXIT_VM_START, EXIT_TIMEOUT or
    EXIT_GUEST_VCAN, each after a clear log line saying why.
    """
    start = time.monotonic()
    try:
        prereqs.ensure_debian_packages(config.install, log)
        vng = prereqs.ensure_vng(config.install, log)
        kernel = _pick_kernel(config)
    except prereqs.PrerequisiteError as error:
        log(f"ERROR: cannot start the vcan VM: {error}")
        return RunResult("vm", EXIT_PREREQUISITES, time.monotonic() - start)
    log(f"prerequisites ready after {time.monotonic() - start:.1f} s")

    guest_args = list(pytest_args)
    extra_env: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="fourwics-vm-") as tmp:
        spec_dir = Path(tmp)
        if config.preselect:
            collect_start = time.monotonic()
            selected = preselect(pytest_args)
            log(f"host pre-collection took {time.monotonic() - collect_start:.1f} s")
            if selected is not None and not selected:
                log("ERROR: no test matches -m vcan with these arguments (pytest exit 5)")
                return RunResult("vm", 5, time.monotonic() - start)
            if selected:
                log(f"host pre-collection: vcan tests in {len(selected)} file(s)")
                allow = spec_dir / "selected.txt"
                allow.write_text("".join(f"{p}\n" for p in sorted(map(str, selected))))
                guest_args = ["-p", "hil.vm.collect_plugin", *guest_args]
                extra_env[collect_plugin.ALLOW_ENV] = str(allow)
        write_guest_spec(
            spec_dir, guest_args, python_dirs() if config.cached_python else (), extra_env
        )
        return boot_and_run(vng, kernel, config, spec_dir, start)


def boot_and_run(
    vng: Path, kernel: prereqs.Kernel, config: VmConfig, spec_dir: Path, start: float
) -> RunResult:
    """Start ``vng`` for a prepared spec_dir and wait; ``start`` is the run's monotonic start."""
    cmd = vng_command(vng, kernel, config, spec_dir)
    env = dict(os.environ)
    # vng runs its helper scripts (virtme-run ...) from PATH: put the venv's bin first.
    env["PATH"] = f"{vng.parent}{os.pathsep}{env.get('PATH', '')}"
    log(
        f"booting {kernel.image} ({config.accel.upper()}, {config.cpus} vCPU, "
        f"{config.memory}, timeout {config.timeout_s:.0f} s)"
    )
    log("running: " + shlex.join(cmd))
    boot_start = time.monotonic()
    proc = subprocess.Popen(
        cmd,
        cwd=REPO_DIR,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    assert proc.stdout is not None
    pump = _OutputPump(proc.stdout, boot_start)
    pump.start()
    remaining = config.timeout_s - (time.monotonic() - start)
    try:
        code = proc.wait(timeout=max(remaining, 1.0))
    except subprocess.TimeoutExpired:
        _stop(proc)
        pump.join(timeout=5.0)
        stage = "before the guest started" if pump.guest_up_s is None else "while running"
        log(f"ERROR: VM run timed out after {config.timeout_s:.0f} s ({stage}); killed it")
        return RunResult("vm", EXIT_TIMEOUT, time.monotonic() - start, pump.guest_up_s)
    vm_s = time.monotonic() - boot_start
    pump.join(timeout=5.0)
    if pump.last_line_s is not None:
        log(f"VM exited {vm_s:.1f} s after launch (last output at {pump.last_line_s:.1f} s)")
    total_s = time.monotonic() - start
    return _interpret(code, pump, total_s)


def _pick_kernel(config: VmConfig) -> prereqs.Kernel:
    if config.kernel is None:
        kernel = prereqs.find_vcan_kernel()
        if kernel is None:
            raise prereqs.PrerequisiteError(
                "no /boot/vmlinuz-* with a vcan module in /lib/modules (install linux-image-amd64)"
            )
        return kernel
    if not config.kernel.is_file():
        raise prereqs.PrerequisiteError(f"kernel image {config.kernel} does not exist")
    return prereqs.Kernel(config.kernel, config.kernel.name.removeprefix("vmlinuz-"))


def _interpret(code: int, pump: _OutputPump, total_s: float) -> RunResult:
    boot_s = pump.guest_up_s
    if boot_s is None:
        log(f"ERROR: the VM did not start (vng/qemu exit code {code}); last output:")
        for line in pump.tail:
            log("    " + line)
        return RunResult("vm", EXIT_VM_START, total_s)
    vcan_s = "" if pump.vcan_ready_s is None else f", vcan ready at {pump.vcan_ready_s:.1f} s"
    log(f"boot time {boot_s:.1f} s{vcan_s} ({pump.guest_uptime_text})")
    if code == EXIT_GUEST_VCAN:
        log("ERROR: the guest could not set up vcan (see FOURWICS_VM_ERROR above)")
    else:
        log(f"pytest exit code {code}; total VM run {total_s:.1f} s")
    return RunResult("vm", code, total_s, boot_s)


def run(mode: Mode, config: VmConfig, pytest_args: Sequence[str]) -> RunResult:
    """Run the vcan tests: ``host`` (host vcan required), ``vm``, or ``auto`` (host if able)."""
    if mode in ("auto", "host") and prepare_host_vcan(config.vcan_count):
        return run_on_host(pytest_args)
    if mode == "host":
        log("ERROR: --mode host, but the host has no usable vcan0 (and modprobe vcan failed)")
        return RunResult("host", EXIT_PREREQUISITES, 0.0)
    if mode == "auto":
        log("no SocketCAN on this host: running the vcan tests in a VM")
    return run_in_vm(config, pytest_args)
