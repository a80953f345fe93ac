"""``fourwics node NAME``: run one HIL node process (plant, center, local_x, centralized, logger).

Reads the run configuration (``--config DIR/run_config.json``, else the defaults);
``--bus``, ``--clock`` and ``--out`` override it. A node started alone (no ``--config``)
writes its internals (ready file, stats) to ``--out DIR`` if given, else to a temporary
folder removed at exit: nothing lands in the current directory. The logger alone needs
``--out`` (its run.mcap goes there). Exit codes: 0 normal end (plant:
scenario done; others: SIGTERM/SIGINT), 2 bad input or configuration, 1 crash or a
failed start (plant: an expected node never reported READY).
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import threading
from dataclasses import replace
from typing import Any

from firmware_py.comm.keys import node_pairs
from hil.cli import UserError
from hil.cli.progress import StatusLine, on_tty
from hil.nodes.build import build_node
from hil.runtime.config import CLOCKS, DBC_NODES, DEVELOPMENT_WARNING, NODE_NAMES, RunConfig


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
    p.add_argument("--out", metavar="DIR",
                   help="folder for the node's internals (default: the config's; alone: a "
                        "temporary folder removed at exit)")
    p.add_argument("--startup-timeout", type=float, metavar="S",
                   help="plant: seconds to wait for every controller's first status frame "
                        f"(default: the config's, {RunConfig.startup_timeout_s:g})")
    keys = p.add_mutually_exclusive_group()
    keys.add_argument("--keys", metavar="FILE",
                      help="SecOC key file (default: the config's; an --external node of a "
                           "run takes the run's, DIR/secoc/keys.json)")
    keys.add_argument("--development-keys", action="store_true",
                      help="the public development keys (the status line says so)")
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
        if getattr(args, "keys", None):
            over["keys_path"] = args.keys
            over["development_keys"] = False
        if getattr(args, "development_keys", False):
            over["development_keys"] = True
        if args.startup_timeout is not None:
            if not args.startup_timeout > 0:
                raise ValueError(f"--startup-timeout must be > 0 s, got {args.startup_timeout:g}")
            over["startup_timeout_s"] = args.startup_timeout
        return replace(cfg, **over) if over else cfg
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.WARNING),
                        stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    cfg = load_config(args)
    if args.config or args.out:
        return _run(args, cfg)
    if args.name == "logger":
        raise UserError("the logger alone needs --out DIR (its run.mcap goes there)")
    with tempfile.TemporaryDirectory(prefix=f"fourwics-{args.name}-") as tmp:
        return _run(args, replace(cfg, out_dir=tmp))


def _run(args: argparse.Namespace, cfg: RunConfig) -> int:
    from hil.can.bus import BusUnavailableError

    try:
        if node_pairs(DBC_NODES[args.name]):  # no key set: one line before anything runs
            cfg.key_ring(DBC_NODES[args.name])
        node = build_node(args.name, cfg)
    except (ValueError, OSError) as exc:
        raise UserError(f"{args.name}: {exc}") from exc
    from hil.nodes.plant import StartupTimeoutError

    done = threading.Event()
    status = threading.Thread(target=_status_line, args=(args.name, node, done), daemon=True)
    if on_tty():  # an orchestrated node has no terminal: no thread at all
        status.start()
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
    finally:
        done.set()
        if status.is_alive():
            status.join(1.0)


def _status_line(name: str, node: Any, done: threading.Event) -> None:
    """A node run by hand on a terminal: state and frame counts, twice a second."""
    dev = getattr(getattr(node, "cfg", None), "development_keys", False)
    line = StatusLine(f"fourwics node {name}" + (f" [{DEVELOPMENT_WARNING}]" if dev else ""))
    while not done.wait(0.5):
        io = getattr(node, "io", None)
        if io is None:
            line.show("opening the bus")
            continue
        line.show(f"{getattr(node.state, 'name', node.state)}, rx {io.rx.good} good / "
                  f"{io.rx.frames}, tx {io.tx.frames}, deadline misses {node.deadline_misses}"
                  " (Ctrl-C stops)")
    line.close()
