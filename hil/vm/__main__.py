"""``python -m hil.vm [options] [pytest args]``: run the vcan tests on real SocketCAN.

Options below configure the harness; every other argument (and everything after ``--``)
goes to pytest, e.g. ``python -m hil.vm -k smoke -x``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from hil.vm import runner


def build_parser() -> argparse.ArgumentParser:
    """Argument parser for the harness options (pytest args are collected separately)."""
    defaults = runner.VmConfig()
    parser = argparse.ArgumentParser(
        prog="python -m hil.vm",
        description=(
            "Run 'pytest -m vcan' on a real SocketCAN vcan0: directly when the host has "
            "vcan, otherwise inside a virtme-ng VM. Unknown arguments go to pytest."
        ),
        allow_abbrev=False,
    )
    parser.add_argument(
        "--mode",
        choices=["auto", "host", "vm"],
        default="auto",
        help="auto: host vcan if usable, else VM (default); host: host only; vm: always VM",
    )
    parser.add_argument("--vm-cpus", type=int, default=defaults.cpus, help="guest vCPUs")
    parser.add_argument(
        "--vm-memory", default=defaults.memory, help="guest RAM, QEMU -m syntax (default 2G)"
    )
    parser.add_argument(
        "--vm-timeout",
        type=float,
        default=defaults.timeout_s,
        help="limit for the whole VM run incl. boot, seconds (default 1200)",
    )
    parser.add_argument(
        "--vm-accel",
        choices=["tcg", "kvm"],
        default=defaults.accel,
        help="tcg (default; KVM hangs on the project machines) or kvm",
    )
    parser.add_argument("--vm-kernel", type=Path, default=None, help="kernel image to boot")
    parser.add_argument(
        "--vm-arg", action="append", default=[], help="extra argument for vng (repeatable)"
    )
    parser.add_argument(
        "--vcan-count",
        type=int,
        default=defaults.vcan_count,
        help="create vcan0..vcan<N-1> (default 6)",
    )
    parser.add_argument(
        "--rw-repo",
        action="store_true",
        help="let the guest write into the repo (default: writes go to a discarded overlay)",
    )
    parser.add_argument(
        "--no-preselect",
        action="store_true",
        help="let the guest collect all test files (default: host collects, guest skips others)",
    )
    parser.add_argument(
        "--no-cached-python",
        action="store_true",
        help="do not remount the python install and venv with the 9p cache in the guest",
    )
    parser.add_argument(
        "--no-install", action="store_true", help="do not apt-get/pip install missing tools"
    )
    return parser


def parse_args(argv: Sequence[str]) -> tuple[runner.Mode, runner.VmConfig, list[str]]:
    """Split ``argv`` into (mode, VM config, pytest args); raises ValueError on bad values."""
    args_list = list(argv)
    pytest_tail: list[str] = []
    if "--" in args_list:
        split = args_list.index("--")
        args_list, pytest_tail = args_list[:split], args_list[split + 1 :]
    args, unknown = build_parser().parse_known_args(args_list)
    config = runner.VmConfig(
        cpus=args.vm_cpus,
        memory=args.vm_memory,
        timeout_s=args.vm_timeout,
        accel=args.vm_accel,
        vcan_count=args.vcan_count,
        kernel=args.vm_kernel,
        writable_repo=args.rw_repo,
        install=not args.no_install,
        preselect=not args.no_preselect,
        cached_python=not args.no_cached_python,
        extra_vng_args=tuple(args.vm_arg),
    )
    return args.mode, config, [*unknown, *pytest_tail]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns pytest's exit code or a harness error code (96-99)."""
    try:
        mode, config, pytest_args = parse_args(sys.argv[1:] if argv is None else argv)
    except ValueError as error:
        runner.log(f"ERROR: {error}")
        return 2
    result = runner.run(mode, config, pytest_args)
    boot = "" if result.boot_s is None else f", boot {result.boot_s:.1f} s"
    runner.log(
        f"done: mode={result.mode}, exit code {result.exit_code}, "
        f"total {result.total_s:.1f} s{boot}"
    )
    return result.exit_code


if __name__ == "__main__":
    sys.exit(main())
