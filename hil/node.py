"""``python -m hil.node NAME ...``: the same as ``fourwics node NAME ...``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hil.cli import UserError
from hil.commands.node import add_arguments, run


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.node", description="run one HIL node")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except UserError as exc:
        print(f"hil.node {args.name}: error: {exc}", file=sys.stderr)  # noqa: T201 - CLI
        return 2


if __name__ == "__main__":
    sys.exit(main())
