"""Small queries tests use to find out where they run and whether vcan is usable.

Library code (no pytest import); the pytest glue is :mod:`hil.vm.pytest_support`.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Set to ``1`` by the VM harness inside the guest (timing there is emulated by TCG).
IN_VM_ENV = "FOURWICS_IN_VM"
#: Set to ``1`` to let vcan tests skip instead of fail when no vcan interface exists.
ALLOW_NO_VCAN_ENV = "FOURWICS_ALLOW_NO_VCAN"

SYS_CLASS_NET = Path("/sys/class/net")
# include/uapi/linux/if.h and if_arp.h
_IFF_UP = 0x1
_ARPHRD_CAN = 280


def _truthy(value: str | None) -> bool:
    return value is not None and value.strip().lower() in {"1", "true", "yes", "on"}


def in_vm() -> bool:
    """True when running inside the harness VM (``FOURWICS_IN_VM=1``): relax timing checks."""
    return _truthy(os.environ.get(IN_VM_ENV))


def allow_no_vcan() -> bool:
    """True when ``FOURWICS_ALLOW_NO_VCAN=1``: missing vcan means skip, not fail."""
    return _truthy(os.environ.get(ALLOW_NO_VCAN_ENV))


def _read_int(path: Path) -> int | None:
    try:
        return int(path.read_text().strip(), 0)
    except (OSError, ValueError):
        return None


def is_can_interface(name: str, sys_class_net: Path = SYS_CLASS_NET) -> bool:
    """True when ``name`` exists and is a CAN-type link (vcan or a real CAN controller)."""
    return _read_int(sys_class_net / name / "type") == _ARPHRD_CAN


def is_up(name: str, sys_class_net: Path = SYS_CLASS_NET) -> bool:
    """True when the interface's administrative UP flag is set.

    vcan reports ``operstate`` as ``unknown`` even when up, so read ``flags`` instead.
    """
    flags = _read_int(sys_class_net / name / "flags")
    return flags is not None and bool(flags & _IFF_UP)


def vcan_available(name: str = "vcan0", sys_class_net: Path = SYS_CLASS_NET) -> bool:
    """True when ``name`` is a CAN interface that is up, i.e. python-can socketcan can use it."""
    return is_can_interface(name, sys_class_net) and is_up(name, sys_class_net)


def vcan_interfaces(sys_class_net: Path = SYS_CLASS_NET) -> list[str]:
    """Names of all CAN interfaces that are up, sorted (e.g. ``["vcan0", "vcan1"]``)."""
    try:
        names = [p.name for p in sys_class_net.iterdir()]
    except OSError:
        return []
    return sorted(n for n in names if vcan_available(n, sys_class_net))


def missing_vcan_message(name: str = "vcan0") -> str:
    """One-line explanation for a test that needs ``name`` but cannot find it up."""
    return (
        f"SocketCAN interface {name!r} is missing or down. Run the vcan tests with "
        f"'bash hil/vm/run-vcan-tests.sh' (boots a VM with vcan when the host has none), or "
        f"set {ALLOW_NO_VCAN_ENV}=1 to skip them."
    )
