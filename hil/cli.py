"""The ``fourwics`` command line: one subcommand per module in :mod:`hil.commands`.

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

# Modules under hil.commands, in the order they appear in --help.
COMMAND_MODULES: tuple[str, ...] = (
    "sim", "compare", "bench", "design",  # offline
    "dbc",  # the CAN contract
    "hil", "node", "analyze", "loadgen",  # HIL runtime and log analysis
    "faults",  # fault campaign and fuzzing
)


class UserError(Exception):
    """A problem with the user's input: printed as one line, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fourwics",
        description="4WICS active suspension: offline simulation, CAN contract and HIL runs.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"hil.commands.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (UserError, ValueError) as exc:
        print(f"fourwics {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fourwics {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
