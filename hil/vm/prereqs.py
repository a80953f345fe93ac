"""Find (and on Debian, install) what the vcan VM needs: qemu, a kernel with vcan.ko, tools."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

BOOT_DIR = Path("/boot")
MODULES_DIR = Path("/lib/modules")
QEMU_BINARY = "qemu-system-x86_64"
VIRTME_NG_REQUIREMENT = "virtme-ng>=1.30"
# Module file names as Debian and other distributions compress them.
_VCAN_MODULE_NAMES = ("vcan.ko", "vcan.ko.xz", "vcan.ko.zst", "vcan.ko.gz")

Logger = Callable[[str], None]


class PrerequisiteError(RuntimeError):
    """Something the VM run needs is missing and could not be installed."""


@dataclass(frozen=True)
class Kernel:
    """A bootable kernel image and its module release (the /lib/modules/<release> name)."""

    image: Path
    release: str


def _version_key(release: str) -> tuple[int | str, ...]:
    # Natural sort: "6.1.0-58-amd64" after "6.1.0-9-amd64".
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", release))


def has_vcan_module(release: str, modules_dir: Path = MODULES_DIR) -> bool:
    """True when /lib/modules/<release> holds a vcan module."""
    can_dir = modules_dir / release / "kernel" / "drivers" / "net" / "can"
    if any((can_dir / name).is_file() for name in _VCAN_MODULE_NAMES):
        return True
    root = modules_dir / release
    return root.is_dir() and any(
        next(root.rglob(name), None) is not None for name in _VCAN_MODULE_NAMES
    )


def find_vcan_kernel(boot_dir: Path = BOOT_DIR, modules_dir: Path = MODULES_DIR) -> Kernel | None:
    """Newest /boot/vmlinuz-<release> whose modules include vcan, or None."""
    candidates = []
    for image in boot_dir.glob("vmlinuz-*"):
        release = image.name.removeprefix("vmlinuz-")
        if image.is_file() and has_vcan_module(release, modules_dir):
            candidates.append(Kernel(image=image, release=release))
    if not candidates:
        return None
    return max(candidates, key=lambda k: _version_key(k.release))


def _is_static_elf(path: str) -> bool:
    # A dynamically linked ELF names its loader (PT_INTERP) near the start of the file;
    # virtme puts busybox into an initramfs that has no shared libraries.
    try:
        with open(path, "rb") as f:
            head = f.read(8192)
    except OSError:
        return False
    return head.startswith(b"\x7fELF") and b"/ld-linux" not in head and b"ld-musl" not in head


def static_busybox() -> str | None:
    """Path of a statically linked busybox that virtme can use, or None."""
    for name in ("busybox-static", "busybox.static", "busybox"):
        path = shutil.which(name)
        if path and _is_static_elf(path):
            return path
    for path in ("/bin/busybox", "/usr/bin/busybox"):
        if os.path.isfile(path) and _is_static_elf(path):
            return path
    return None


def missing_debian_packages() -> list[str]:
    """Debian packages to install so the VM can boot and the guest can set up vcan."""
    missing = []
    if shutil.which(QEMU_BINARY) is None:
        missing.append("qemu-system-x86")
    if find_vcan_kernel() is None:
        missing.append("linux-image-amd64")
    if static_busybox() is None:
        missing.append("busybox-static")
    if shutil.which("candump") is None:
        missing.append("can-utils")
    if shutil.which("ip") is None:
        missing.append("iproute2")
    if shutil.which("modprobe") is None:
        missing.append("kmod")
    return missing


def _run_logged(cmd: Sequence[str], log: Logger, env: dict[str, str] | None = None) -> None:
    log("running: " + " ".join(cmd))
    # Output goes straight to our stdout/stderr so CI logs show apt's progress and errors.
    result = subprocess.run(list(cmd), env=env, stdin=subprocess.DEVNULL, check=False)
    if result.returncode != 0:
        raise PrerequisiteError(f"command failed with exit code {result.returncode}: {cmd[0]}")


def install_debian_packages(packages: Sequence[str], log: Logger) -> None:
    """apt-get install ``packages`` non-interactively (needs root and apt-get)."""
    if not packages:
        return
    if shutil.which("apt-get") is None:
        raise PrerequisiteError(
            "missing " + ", ".join(packages) + " and apt-get is not available to install them"
        )
    if os.geteuid() != 0:
        raise PrerequisiteError(
            "missing " + ", ".join(packages) + ": run as root so apt-get can install them, or "
            "install them yourself: apt-get install " + " ".join(packages)
        )
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    _run_logged(["apt-get", "update", "-q"], log, env)
    _run_logged(["apt-get", "install", "-y", "-q", "--no-install-recommends", *packages], log, env)


def ensure_debian_packages(install: bool, log: Logger) -> None:
    """Install whatever the VM run needs; raise PrerequisiteError naming what is missing."""
    missing = missing_debian_packages()
    if missing and install:
        log("installing missing packages: " + " ".join(missing))
        install_debian_packages(missing, log)
        missing = missing_debian_packages()
    if missing:
        raise PrerequisiteError(
            "still missing after install: " + ", ".join(missing)
            if install
            else "missing (and --no-install given): " + ", ".join(missing)
        )


def find_vng(python: str = sys.executable) -> Path | None:
    """The ``vng`` script next to ``python`` (the venv's bin directory), else on PATH."""
    beside = Path(python).parent / "vng"
    if beside.is_file():
        return beside
    found = shutil.which("vng")
    return Path(found) if found else None


def ensure_vng(install: bool, log: Logger, python: str = sys.executable) -> Path:
    """Path of ``vng``; pip-installs virtme-ng into ``python``'s environment if allowed."""
    vng = find_vng(python)
    if vng is None and install:
        log(f"virtme-ng not found; installing {VIRTME_NG_REQUIREMENT} with pip")
        _run_logged([python, "-m", "pip", "install", "-q", VIRTME_NG_REQUIREMENT], log)
        vng = find_vng(python)
    if vng is None:
        raise PrerequisiteError(
            f"vng (virtme-ng) not found beside {python} or on PATH; "
            f"install it: pip install '{VIRTME_NG_REQUIREMENT}' (it is in the dev extra)"
        )
    return vng
