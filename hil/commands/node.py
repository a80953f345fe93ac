"""``fourwics node NAME``: run one HIL node process (plant, center, local_x, centralized, logger).

Reads the run configuration (``--config DIR/run_config.json``, else the defaults);
``--bus``, ``--clock`` and ``--out`` override it. Exit codes: 0 normal end (plant:
scenario done; others: SIGTERM/SIGINT), 2 bad input or configuration, 1 crash or a
failed start (plant: an expected node never reported READY).
"""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import replace
from typing import Any

from hil.cli import UserError
from hil.runtime.config import CLOCKS, NODE_NAMES, RunConfig


def register(subparsers: Any) -> None:
    """Add the ``node`` subcommand."""
    p = subparsers.add_parser(
        "node", help="run one HIL node process", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=run)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=NODE_NAMES, metavar="NAME",
                   help=f"node to run: {', '.join(NODE_NAMES)}")
    p.add_argument("--config", metavar="FILE", help="run configuration JSON (run_config.json)")
    p.add_argument("--bus", metavar="SPEC", help="bus spec (auto, udp_multicast:GROUP@PORT, ...)")
    p.add_argument("--clock", choices=CLOCKS, help="realtime or lockstep")
    p.add_argument("--out", metavar="DIR", help="output directory (default: the config's)")
    p.add_argument("--log-level", default="WARNING", help="stderr log level (default WARNING)")


def load_config(args: argparse.Namespace) -> RunConfig:
    """The run configuration with the command-line overrides applied."""
    try:
        cfg = RunConfig.load(args.config) if args.config else RunConfig()
        over: dict[str, Any] = {}
        if args.bus:
            over["bus"] = args.bus
        if args.clock:
            over["clock"] = args.clock
        if args.out:
            over["out_dir"] = args.out
        return replace(cfg, **over) if over else cfg
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from exc


def build_node(name: str, cfg: RunConfig) -> Any:
    """The node object for ``name`` (configuration errors raise ValueError)."""
    if name == "plant":
        from hil.nodes.plant import PlantNode
        return PlantNode(cfg)
    if name in NODE_NAMES and name not in ("plant", "logger"):
        from hil.nodes.controller import ControllerNode
        return ControllerNode(cfg, name)
    if name == "logger":
        from hil.nodes.logger import LoggerNode
        return LoggerNode(cfg)
    raise UserError(f"unknown node {name!r}; nodes: {', '.join(NODE_NAMES)}")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.WARNING),
                        stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    cfg = load_config(args)
    from hil.bus import BusUnavailableError

    try:
        node = build_node(args.name, cfg)
    except (ValueError, OSError) as exc:
        raise UserError(f"{args.name}: {exc}") from exc
    from hil.nodes.plant import StartupTimeoutError

    try:
        return int(node.run())
    except BusUnavailableError as exc:
        raise UserError(f"{args.name}: {exc}") from exc
    except StartupTimeoutError as exc:
        print(f"fourwics node: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        # a ValueError out of the running loop is a crash (exit 1), not a user error
        raise RuntimeError(f"{args.name} crashed: {exc}") from exc
