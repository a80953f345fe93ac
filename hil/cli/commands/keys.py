"""``fourwics keys``: write a SecOC key file (random keys, or the development set)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.cli import UserError
from hil.harness.outputs import check_output


def register(subparsers: Any) -> None:
    """Add the ``keys`` subcommand."""
    p = subparsers.add_parser(
        "keys", help="write a SecOC key file (one key per authenticated node pair)",
        description="Write a key file: a random 128-bit key (Python's secrets) per node pair "
                    "the DBC authenticates, with its key check value. --development writes "
                    "the public development set the HIL and the offline runner use by "
                    "default (it protects nothing; provision your own for a real car).")
    p.add_argument("--out", required=True, type=Path, metavar="FILE", help="key file to write")
    p.add_argument("--name", default="vehicle", help="name recorded in the file")
    p.add_argument("--development", action="store_true", help="the public development set")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from firmware_py.comm.keys import (
        DEVELOPMENT_NAME,
        development_keys,
        key_file_data,
        random_key_data,
    )

    if args.out.exists() and not args.force:
        raise UserError(f"{args.out} exists; --force overwrites it")
    check_output(args.out, "--out")
    if args.development:
        ring = development_keys()
        data = key_file_data({p: k.key for p, k in ring.keys.items()}, DEVELOPMENT_NAME)
    else:
        data = random_key_data(args.name)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(data, indent=1) + "\n")
    args.out.chmod(0o600)  # it holds secrets
    print(f"wrote {args.out}: {len(data['keys'])} pair keys ({data['name']}), mode 0600")
    return 0
