"""The ``fourwics`` command line: one subcommand per module in :mod:`hil.cli.commands`.

Each command module exposes ``register(subparsers) -> None``, which adds its parser and
sets ``func`` (``Callable[[argparse.Namespace], int]``) as the parser default. Errors a
user can cause raise :class:`UserError` (or ``ValueError``) and become a one-line
message and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# Modules under hil.cli.commands, in the order they appear in --help.
COMMAND_MODULES: tuple[str, ...] = (
    "sim", "compare", "tradeoff", "bench", "design",  # offline
    "sweep", "bench_sweep",  # offline runs over a grid of conditions
    "dbc", "keys",  # the CAN contract, its SecOC keys
    "hil", "node", "analyze", "replay", "loadgen", "bench_hil",  # HIL runtime, logs
    "faults",  # fault campaign and fuzzing
    "firmware",  # deployable bundles of a controller node
)

# The commands that read or write MF4 logs. For the others asammdf (the `logs` extra) is
# kept from loading: python-can imports it, and pandas with it, on `import can` when it
# is installed - about 2 s more for every node process, minutes under emulation.
MF4_COMMANDS = frozenset({"analyze", "bench_hil"})


class UserError(Exception):
    """A problem with the user's input: printed as one line, exit code 2."""


def version_text() -> str:
    """``fourwics --version``: package, shipped calibration versions, DBC SHA-256."""
    import hashlib
    from importlib.metadata import PackageNotFoundError, version

    from firmware_py.calibration import default_calibration_path, load_calibration
    from firmware_py.comm.codec import DBC_PATH

    try:
        pkg = version("fourwics")
    except PackageNotFoundError:
        pkg = "unknown (not installed)"
    lines = [f"fourwics {pkg}"]
    for kind in ("4wics", "centralized", "centralized-preview"):
        path = default_calibration_path(kind)
        try:
            cal = load_calibration(path)
            lines.append(f"calibration {kind}: {cal.calibration_version} ({path.name})")
        except ValueError as exc:
            lines.append(f"calibration {kind}: unavailable ({exc})")
    digest = hashlib.sha256(DBC_PATH.read_bytes()).hexdigest()
    lines.append(f"DBC {DBC_PATH.name}: sha256 {digest}")
    from hil.bench.build import build_info

    b = build_info()
    lines.append(f"build: {b['build']} ({len(b['compiled'])} of "
                 f"{len(b['compiled']) + len(b['pure'])} hot modules compiled)")
    return "\n".join(lines)


class _VersionAction(argparse.Action):
    """Like argparse's version action, but computed only when asked for."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0,
                         help="show the version, calibration versions and DBC hash")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        print(version_text())
        parser.exit()


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line, or with ``only`` (a module of :data:`COMMAND_MODULES`) just
    that subcommand: a node process then imports only what it runs (seconds under
    emulation), not every command's dependencies."""
    parser = argparse.ArgumentParser(
        prog="fourwics",
        description="4WICS active suspension: offline simulation, CAN contract and HIL runs.",
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES if only is None else (only,):
        importlib.import_module(f"hil.cli.commands.{name}").register(sub)
    return parser


def _command_module(argv: Sequence[str]) -> str | None:
    """The command module the first argument names (subcommand ``bench-hil`` is module
    ``bench_hil``), None for options, help or an unknown command (the full parser then
    lists the choices)."""
    if not argv or argv[0].startswith("-"):
        return None
    name = argv[0].replace("-", "_")
    return name if name in COMMAND_MODULES else None


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    module = _command_module(args_in)
    if argv is None and module not in MF4_COMMANDS and "can" not in sys.modules:
        sys.modules.setdefault("asammdf", None)  # type: ignore[arg-type]  # a process start
    parser = build_parser(module)
    args = parser.parse_args(args_in)
    try:
        return int(args.func(args))
    except (UserError, ValueError) as exc:
        print(f"fourwics {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fourwics {args.command}: interrupted", file=sys.stderr)
        return 130
