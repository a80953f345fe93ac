"""Run one HIL session: start the node processes, watch them, stop them, collect the facts.

Order: validate everything (names, duration, each node's own set-up, bus, a usable
run folder) before any process starts or any file is written; clear an earlier run
from the folder; write ``RUN/nodes/run_config.json`` (layout: :mod:`hil.harness.run_folder`);
start the logger and wait for ``RUN/nodes/logger.ready``; start the controller nodes
(not the ``external`` ones: those are run by someone else on the same bus, possibly on
another host); start the plant; wait for the plant to exit; SIGTERM the controllers,
then the logger (last, so it records the tail), SIGKILL whatever outlives
``stop_timeout_s``.

Every child runs in its own session (Ctrl-C in the terminal reaches only the
orchestrator, which then stops the children in order) and gets ``PR_SET_PDEATHSIG``
(SIGTERM) so that no child outlives an orchestrator killed by SIGKILL. Children are
reaped with :func:`os.wait4` for their CPU time; the CPU time of the run window (road
start to plant exit) comes from ``/proc/PID/stat`` snapshots.

Progress: the plant writes ``RUN/nodes/plant.progress`` (simulated and total seconds) at
road start and every 50 cycles; the orchestrator polls that file (no bus traffic, no CPU),
and its first appearance marks the start of the run window for the CPU figures.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

from firmware_py.comm.keys import provision_keys
from hil.can.bus import BusUnavailableError, open_bus, resolve_bus_spec, udp_spec
from hil.can.topology import resolve_topology, topology_specs
from hil.harness.run_folder import (
    MCAP_NAME,
    NODE_DIR,
    RUN_CONFIG_NAME,
    TIMER_FLOOR_NAME,
    TRANSPORT_FLOOR_NAME,
    RunFolderError,
    check_run_folder,
    clear_earlier_run,
    drop_empty_logs,
    key_state_dir,
    make_run_folder,
    run_keys_path,
    run_state_dir,
)
from hil.runtime import launch
from hil.runtime.config import NODE_NAMES, RunConfig

LOGGER_READY_NAME = "logger.ready"
PROGRESS_NAME = "plant.progress"
UDP_PORT_RANGE = (20000, 60999)
STDERR_TAIL_LINES = 20


class OrchestratorError(ValueError):
    """Bad input detected before any process started (exit code 2)."""


@dataclass(frozen=True)
class OrchestratorOptions:
    """Knobs of the orchestration itself (not of the run).

    :param logger_ready_timeout_s: wall time to wait for ``OUT/logger.ready``.
    :param stop_timeout_s: after SIGTERM, wall time before SIGKILL.
    :param tail_grace_s: wall time the logger keeps running after the plant exits.
    :param poll_s: child-status poll interval.
    :param node_command: argv prefix of a node (``NAME --config FILE`` appended);
        None runs ``fourwics node`` (:func:`hil.runtime.launch.node_command`).
    :param extra_env: environment additions for every child.
    :param node_bus: a bus spec per node name instead of the run's (fault injection: a
        ``fourwics_faults`` spec wrapping the run's bus); such a node reads its own
        ``NODE.run_config.json`` with that bus (it opens the run's topology itself).
    :param schedule: timed actions during the run (fault campaign: kill, restart, rogue
        processes); see :class:`RunSchedule`.
    """

    logger_ready_timeout_s: float = 30.0
    stop_timeout_s: float = 5.0
    tail_grace_s: float = 0.3
    poll_s: float = 0.05
    node_command: tuple[str, ...] | None = None
    extra_env: tuple[tuple[str, str], ...] = ()
    progress_interval_s: float = 1.0
    node_bus: tuple[tuple[str, str], ...] = ()
    schedule: RunSchedule | None = None
    transport_floor_pings: int = 200  # before the run (0: skip), see hil.harness.transport_floor
    timer_floor_wakeups: int = 2000  # before the run (0: skip), see hil.harness.timer_floor


@dataclass
class ChildInfo:
    """One started node process and what became of it."""

    name: str
    pid: int
    argv: list[str]
    stderr_path: Path
    stdout_path: Path
    popen: subprocess.Popen[bytes] = field(repr=False)
    start_wall_s: float = 0.0
    end_wall_s: float | None = None
    returncode: int | None = None
    cpu_user_s: float | None = None
    cpu_system_s: float | None = None
    max_rss_kb: int | None = None
    cpu_at_road_start_s: float | None = None
    cpu_at_plant_exit_s: float | None = None
    killed: bool = False
    signalled: bool = False  # we sent it SIGTERM

    @property
    def running(self) -> bool:
        return self.returncode is None

    def to_dict(self, window_s: float | None) -> dict[str, Any]:
        total = None
        if self.cpu_user_s is not None and self.cpu_system_s is not None:
            total = self.cpu_user_s + self.cpu_system_s
        life = None if self.end_wall_s is None else self.end_wall_s - self.start_wall_s
        run_cpu = None
        if self.cpu_at_road_start_s is not None:
            end_cpu = self.cpu_at_plant_exit_s if self.cpu_at_plant_exit_s is not None else total
            if end_cpu is not None:
                run_cpu = max(end_cpu - self.cpu_at_road_start_s, 0.0)
        return {
            "pid": self.pid,
            "argv": self.argv,
            "exit_code": self.returncode,
            "killed": self.killed,
            "cpu_s": total,
            "cpu_user_s": self.cpu_user_s,
            "cpu_system_s": self.cpu_system_s,
            "lifetime_s": life,
            "cpu_percent_lifetime": None if total is None or not life else 100.0 * total / life,
            "cpu_s_run": run_cpu,
            "cpu_percent_run": (None if run_cpu is None or not window_s
                                else 100.0 * run_cpu / window_s),
            "max_rss_kb": self.max_rss_kb,
            "stderr_path": str(self.stderr_path),
            "stderr_tail": stderr_tail(self.stderr_path),
        }


@dataclass
class RunOutcome:
    """What :func:`run_hil` observed. ``status``: completed, crashed or interrupted."""

    config: RunConfig
    out_dir: Path
    status: str
    message: str
    children: dict[str, ChildInfo]
    road_start_wall_s: float | None
    plant_exit_wall_s: float | None
    sim_s: float
    start_wall_s: float
    end_wall_s: float
    failed_node: str | None = None
    orchestrator_cpu_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status == "completed"

    @property
    def run_window_s(self) -> float | None:
        if self.road_start_wall_s is None or self.plant_exit_wall_s is None:
            return None
        return max(self.plant_exit_wall_s - self.road_start_wall_s, 1e-9)

    def processes(self) -> dict[str, Any]:
        """``processes.<node>`` of the report (CPU s, CPU % of one core, exit codes)."""
        window = self.run_window_s
        out: dict[str, Any] = {n: c.to_dict(window) for n, c in self.children.items()}
        for name in self.config.external:
            out[name] = {"external": True, "exit_code": None}
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "message": self.message,
            "failed_node": self.failed_node,
            "start_wall_s": self.start_wall_s,
            "end_wall_s": self.end_wall_s,
            "road_start_wall_s": self.road_start_wall_s,
            "plant_exit_wall_s": self.plant_exit_wall_s,
            "run_window_s": self.run_window_s,
            "sim_s": self.sim_s,
            "orchestrator_cpu_s": self.orchestrator_cpu_s,
            "processes": self.processes(),
        }


# -- input checks --------------------------------------------------------------------


def check_out_dir(path: Path) -> Path:
    """Create ``path`` if needed and prove it is writable; raises OrchestratorError."""
    try:
        return make_run_folder(Path(path))
    except RunFolderError as exc:
        raise OrchestratorError(str(exc)) from exc


def _listening_udp_ports() -> set[int]:
    ports: set[int] = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            if len(parts) > 1 and ":" in parts[1]:
                with contextlib.suppress(ValueError):
                    ports.add(int(parts[1].rsplit(":", 1)[1], 16))
    return ports


def pick_udp_port(rng: random.Random | None = None) -> int:
    """A UDP port in :data:`UDP_PORT_RANGE` that no socket on this host has bound."""
    rng = rng or random.SystemRandom()
    used = _listening_udp_ports()
    for _ in range(1000):
        port = rng.randint(*UDP_PORT_RANGE)
        if not used & set(range(port, port + 5)):  # a split topology uses PORT..PORT+4
            return port
    raise OrchestratorError("no free UDP port found for the run's udp_multicast bus")


def resolve_run_bus(spec: str, *, external: Sequence[str] = ()) -> str:
    """The concrete bus spec of a run: a run-unique udp_multicast port where needed.

    ``auto`` without vcan0 and ``udp_multicast[:GROUP]`` without ``@PORT`` get a free
    port, so parallel runs never hear each other. With external nodes the default
    port is kept (they were started with the default configuration); give
    ``--bus udp_multicast:GROUP@PORT`` to choose one.
    """
    try:
        resolved = resolve_bus_spec(spec)
    except BusUnavailableError as exc:
        raise OrchestratorError(str(exc)) from exc
    if resolved.interface != "udp_multicast" or "port" in resolved.kwargs:
        if resolved.interface == "udp_multicast":
            return udp_spec(int(resolved.kwargs["port"]), resolved.channel or "")
        return spec if spec != "auto" else f"{resolved.interface}:{resolved.channel}"
    group = resolved.channel or ""
    if external:
        from hil.can.bus import DEFAULT_UDP_PORT

        return udp_spec(DEFAULT_UDP_PORT, group)
    return udp_spec(pick_udp_port(), group)


def validate_config(cfg: RunConfig) -> None:
    """Checks beyond RunConfig's own: external nodes must belong to the run."""
    expected = set(cfg.controller_nodes)
    bad = [n for n in cfg.external if n not in expected]
    if bad:
        raise OrchestratorError(
            f"--external {', '.join(bad)}: not a controller node of controller "
            f"{cfg.controller!r} (its nodes: {', '.join(cfg.controller_nodes) or 'none'})"
        )
    for path in (cfg.params_path, cfg.calibration_4wics, cfg.calibration_centralized):
        if path is not None and not Path(path).is_file():
            raise OrchestratorError(f"no such file: {path}")


def preflight_nodes(cfg: RunConfig) -> None:
    """Build every node this run starts, in this process, as the node process would.

    This is what a node checks before it opens the bus: vehicle parameters, the road
    (a CSV profile long enough for the duration), the calibration for this vehicle. A
    failure here is bad input (exit code 2) found before any process starts. Building
    a node object opens nothing and writes nothing (about 0.2 s for the plant).
    """
    from firmware_py.calibration import load_calibration
    from hil.nodes.build import build_node

    for cal in (cfg.calibration_4wics, cfg.calibration_centralized):
        if cal is not None:  # first alone, so that the message names the file
            try:
                load_calibration(cal)
            except ValueError as exc:
                raise OrchestratorError(f"--calibration {cal}: {exc}") from exc
    for name in ("plant", *(n for n in cfg.controller_nodes if n not in cfg.external)):
        try:
            build_node(name, cfg)
        except (ValueError, OSError, KeyError) as exc:
            raise OrchestratorError(str(exc).splitlines()[0] if str(exc) else repr(exc)
                                    ) from exc


def prepare_run(cfg: RunConfig) -> RunConfig:
    """Validate ``cfg``, then create (or clear) its run folder and write the node config.

    ``cfg.out_dir`` is the run folder (layout in :mod:`hil.harness.run_folder`). Every check
    comes first (the folder, the nodes' own set-up, the bus); only then is anything
    created or removed: an earlier run's artefacts, by name. Returns the configuration
    the nodes get: ``out_dir`` is ``RUN/nodes`` (their internals), ``mcap_path`` is
    ``RUN/run.mcap``, and a concrete bus spec. Raises OrchestratorError (a ValueError)
    before anything was started or written.
    """
    validate_config(cfg)
    run_dir = Path(cfg.out_dir)
    try:
        check_run_folder(run_dir)
    except RunFolderError as exc:
        raise OrchestratorError(str(exc)) from exc
    preflight_nodes(cfg)
    bus = resolve_run_bus(cfg.bus, external=cfg.external)
    try:  # the bus must open here, or no node could open it
        open_bus(bus).shutdown()
        # external nodes were started with the default configuration: one bus
        topology = ("single" if cfg.topology == "auto" and cfg.external
                    else resolve_topology(cfg.topology, bus))
        if topology == "split":
            for spec in topology_specs(bus).values():
                open_bus(spec).shutdown()
    except (BusUnavailableError, ValueError) as exc:
        raise OrchestratorError(str(exc).splitlines()[0]) from exc
    run_dir = check_out_dir(run_dir)
    clear_earlier_run(run_dir)
    nodes = run_dir / NODE_DIR
    nodes.mkdir(exist_ok=True)
    keys_path, state_dir = cfg.keys_path, cfg.state_dir
    if not cfg.development_keys and not keys_path:
        # no public keys by default: a fresh random key set of this run (mode 0600)
        keys_path = str(provision_keys(run_keys_path(run_dir), f"run {run_dir.name}"))
    if state_dir is None:
        state_dir = str(run_state_dir(run_dir) if cfg.development_keys or not cfg.keys_path
                        else key_state_dir(Path(keys_path)))  # type: ignore[arg-type]
    final = replace(cfg, out_dir=str(nodes), mcap_path=str(run_dir / MCAP_NAME), bus=bus,
                    topology=topology, keys_path=keys_path, state_dir=state_dir)
    (nodes / RUN_CONFIG_NAME).write_text(final.to_json() + "\n")
    return final


# -- children ------------------------------------------------------------------------


def stderr_tail(path: Path, lines: int = STDERR_TAIL_LINES) -> str:
    """The last ``lines`` lines of a child's stderr file ('' when absent)."""
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 16384))
            text = f.read().decode(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.splitlines()[-lines:])


def node_config(name: str, cfg: RunConfig, options: OrchestratorOptions) -> Path:
    """The run configuration file node ``name`` reads: the run's, or with its own bus
    (:attr:`OrchestratorOptions.node_bus`) its own, written next to it."""
    out = Path(cfg.out_dir)
    spec = dict(options.node_bus).get(name)
    if spec is None:
        return out / RUN_CONFIG_NAME
    path = out / f"{name}.{RUN_CONFIG_NAME}"
    path.write_text(replace(cfg, bus=spec, topology="single").to_json() + "\n")
    return path


def node_argv(name: str, config_path: Path, options: OrchestratorOptions) -> list[str]:
    """Command line of node ``name`` reading ``config_path``."""
    if options.node_command is None:
        return launch.node_command(name, config_path)
    return [*options.node_command, name, "--config", str(config_path)]


def start_child(name: str, cfg: RunConfig, options: OrchestratorOptions) -> ChildInfo:
    """Start node ``name`` in its own session; stdout and stderr go to ``NODES/NAME.log``.

    :func:`hil.runtime.launch.spawn` (the one launcher: the child gets SIGTERM if the
    orchestrator dies, even by SIGKILL) plus a :class:`ChildInfo`.
    """
    out = Path(cfg.out_dir)
    argv = node_argv(name, node_config(name, cfg, options), options)
    # one log per node, both streams (a node prints little; empty logs are dropped)
    popen = launch.spawn(name, argv, out, dict(options.extra_env))
    log_path = launch.log_path(name, out)
    return ChildInfo(name, popen.pid, argv, log_path, log_path, popen, time.monotonic())


def reap(child: ChildInfo, *, block: bool = False) -> bool:
    """Collect ``child`` if it exited (its exit code and rusage); True when it has."""
    if child.returncode is not None:
        return True
    try:
        pid, status, usage = os.wait4(child.pid, 0 if block else os.WNOHANG)
    except ChildProcessError:
        child.returncode = child.popen.returncode if child.popen.returncode is not None else -1
        child.end_wall_s = time.monotonic()
        return True
    if pid == 0:
        return False
    child.returncode = os.waitstatus_to_exitcode(status)
    child.popen.returncode = child.returncode  # Popen must not wait for it again
    child.end_wall_s = time.monotonic()
    child.cpu_user_s = usage.ru_utime
    child.cpu_system_s = usage.ru_stime
    child.max_rss_kb = usage.ru_maxrss
    return True


_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def proc_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a live process from /proc (None if unavailable)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()
    # fields[0] is field 3 (state); utime and stime are fields 14 and 15
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


def stop_children(children: Sequence[ChildInfo], timeout_s: float) -> None:
    """SIGTERM each running child, wait up to ``timeout_s``, then SIGKILL and reap."""
    for c in children:
        if not reap(c):
            c.signalled = True
            with contextlib.suppress(ProcessLookupError):
                os.kill(c.pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not all(reap(c) for c in children):
        time.sleep(0.02)
    for c in children:
        if not reap(c):
            c.killed = True
            with contextlib.suppress(ProcessLookupError):
                os.killpg(c.pid, signal.SIGKILL)  # its own session: the group is its pid
            reap(c, block=True)


def tidy_node_dir(folder: Path) -> None:
    """After a run: drop the readiness files (only meaningful while the nodes live) and
    the empty logs, so ``nodes/`` holds what is worth reading."""
    for ready in folder.glob("*.ready"):
        with contextlib.suppress(OSError):
            ready.unlink()
    drop_empty_logs(folder)


# -- timed actions (fault campaign) ---------------------------------------------------


class RunSchedule(Protocol):
    """Timed actions of a run: ``tick`` is called every poll after the road start with
    the run time (s since the road start); ``finish`` once when the run ends."""

    def tick(self, run_s: float, control: RunControl) -> None: ...

    def finish(self, control: RunControl) -> None: ...


class RunControl:
    """What a :class:`RunSchedule` may do to a running session: kill and restart nodes,
    start and stop extra processes. Killed nodes and extra processes do not fail the run."""

    def __init__(self, cfg: RunConfig, options: OrchestratorOptions,
                 children: dict[str, ChildInfo], on_event: Callable[[str], None]) -> None:
        self.cfg = cfg
        self.options = options
        self.children = children
        self.on_event = on_event
        self.expected_exit: set[str] = set()
        self.events: list[dict[str, Any]] = []  # what was done, wall time in ns (log clock)

    def _note(self, action: str, name: str) -> None:
        self.events.append({"action": action, "node": name, "wall_ns": time.time_ns()})
        self.on_event(f"{action} {name}")

    def kill(self, name: str) -> None:
        """SIGKILL node or extra process ``name`` (no clean-up: a crash)."""
        c = self.children.get(name)
        if c is None or reap(c):
            return
        self.expected_exit.add(name)
        self._note("killed", name)  # the instant of the signal, not of the reaping
        with contextlib.suppress(ProcessLookupError):
            os.killpg(c.pid, signal.SIGKILL)
        reap(c, block=True)
        c.killed = True

    def restart(self, name: str, extra_env: dict[str, str] | None = None) -> None:
        """Start node ``name`` again (its old process info is kept as ``NAME@PID``);
        ``extra_env``: environment additions for the new process."""
        old = self.children.get(name)
        if old is not None:
            if not reap(old):
                self.kill(name)
            old.name = f"{name}@{old.pid}"
            self.children[old.name] = self.children.pop(name)
            self.expected_exit.add(old.name)
        opts = self.options
        if extra_env:
            opts = replace(opts, extra_env=(*opts.extra_env, *extra_env.items()))
        self.children[name] = start_child(name, self.cfg, opts)
        self.expected_exit.discard(name)
        self._note("restarted", name)

    def spawn(self, name: str, argv: Sequence[str]) -> None:
        """Start an extra process ``name`` (both streams in ``NODES/NAME.log``)."""
        out = Path(self.cfg.out_dir)
        popen = launch.spawn(name, argv, out, dict(self.options.extra_env))
        log_path = launch.log_path(name, out)
        self.expected_exit.add(name)
        self.children[name] = ChildInfo(name, popen.pid, list(argv), log_path, log_path,
                                        popen, time.monotonic())
        self._note("spawned", name)

    def stop(self, name: str) -> None:
        """SIGTERM (then SIGKILL) extra process or node ``name``."""
        c = self.children.get(name)
        if c is None or reap(c):
            return
        self.expected_exit.add(name)
        stop_children([c], self.options.stop_timeout_s)
        self._note("stopped", name)


# -- progress ------------------------------------------------------------------------


def read_progress(path: Path) -> tuple[float, float] | None:
    """``(simulated_s, total_s)`` from the plant's progress file (None until it exists).

    The plant writes it at road start (cycle 0), every 50 cycles and at the end.
    """
    try:
        parts = path.read_text().split()
        return float(parts[0]), float(parts[1])
    except (OSError, ValueError, IndexError):
        return None


# -- the run -------------------------------------------------------------------------


class _InterruptedError(Exception):
    pass


ProgressFn = Callable[[float, float, float], None]  # (sim_s, duration_s, wall_s)
EventFn = Callable[[str], None]


def _noop_progress(sim_s: float, duration_s: float, wall_s: float) -> None:
    pass


def _noop_event(text: str) -> None:
    pass


def measure_floor(cfg: RunConfig, pings: int) -> dict[str, Any]:
    """The run's transport floor (:mod:`hil.harness.transport_floor`), written to
    ``NODES/transport_floor.json`` before any node starts (the bus is still idle)."""
    from hil.harness.transport_floor import measure_transport_floor

    try:
        floor = measure_transport_floor(cfg.bus, pings, cfg.realtime_priority)
    except (OSError, ValueError) as exc:  # a floor that cannot be measured is reported
        floor = {"bus": cfg.bus, "pings": pings, "answered": 0, "one_hop_us": None,
                 "error": str(exc)}
    (Path(cfg.out_dir) / TRANSPORT_FLOOR_NAME).write_text(json.dumps(floor, indent=1) + "\n")
    return floor


def measure_timer(cfg: RunConfig, wakeups: int) -> dict[str, Any]:
    """The host's timer floor (:mod:`hil.harness.timer_floor`) at the run's priority,
    written to ``NODES/timer_floor.json`` before any node starts."""
    from hil.harness.timer_floor import measure_timer_floor

    floor = measure_timer_floor(cfg.realtime_priority if cfg.clock == "realtime" else 0,
                                wakeups)
    (Path(cfg.out_dir) / TIMER_FLOOR_NAME).write_text(json.dumps(floor, indent=1) + "\n")
    return floor


def timer_text(floor: dict[str, Any]) -> str:
    """One line: the timer floor's p50/p99 (or why there is none)."""
    lat = floor.get("latency_us")
    if not lat or lat.get("p99") is None:
        return f"not measured ({floor.get('error', 'no wake-ups')})"
    fifo = "SCHED_FIFO" if floor.get("sched_fifo") else "normal priority"
    return (f"wake-up latency p50 {lat['p50']:.0f} us, p99 {lat['p99']:.0f} us "
            f"({floor['wakeups']} wake-ups, {fifo})")


def floor_text(floor: dict[str, Any]) -> str:
    """One line: the floor's one-hop p50/p99 (or why there is none)."""
    hop = floor.get("one_hop_us")
    if not hop or hop.get("p99") is None:
        return f"not measured ({floor.get('error', 'no answers')})"
    return (f"one hop p50 {hop['p50']:.0f} us, p99 {hop['p99']:.0f} us "
            f"({floor['answered']}/{floor['pings']} answered)")


def run_hil(
    cfg: RunConfig,
    options: OrchestratorOptions | None = None,
    *,
    on_progress: ProgressFn = _noop_progress,
    on_event: EventFn = _noop_event,
    install_signal_handlers: bool = True,
) -> RunOutcome:
    """Run one session for an already prepared ``cfg`` (see :func:`prepare_run`).

    Returns a :class:`RunOutcome`; never leaves a child running. With
    ``install_signal_handlers`` SIGINT/SIGTERM to this process stop the run cleanly
    (status ``interrupted``); a second signal kills the children at once.
    """
    opts = options or OrchestratorOptions()
    out = Path(cfg.out_dir)
    children: dict[str, ChildInfo] = {}
    interrupted: list[int] = []
    old_handlers: dict[signal.Signals, Any] = {}

    def handler(signum: int, _frame: Any) -> None:
        interrupted.append(signum)
        if len(interrupted) > 1:  # second Ctrl-C: no more patience
            for c in children.values():
                if c.returncode is None:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(c.pid, signal.SIGKILL)

    def check_interrupt() -> None:
        if interrupted:
            raise _InterruptedError

    if install_signal_handlers and threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old_handlers[sig] = signal.signal(sig, handler)

    t_start = time.monotonic()
    cpu0 = time.process_time()
    status, message, failed = "completed", "", None
    road_start: float | None = None
    plant_exit: float | None = None
    progress_path = out / PROGRESS_NAME
    sim_s = 0.0
    control = RunControl(cfg, opts, children, on_event)
    try:
        controllers = [n for n in cfg.controller_nodes if n not in cfg.external]
        ready_path = out / LOGGER_READY_NAME
        if opts.transport_floor_pings > 0:
            floor = measure_floor(cfg, opts.transport_floor_pings)
            on_event(f"transport floor: {floor_text(floor)}")
        if opts.timer_floor_wakeups > 0 and cfg.clock == "realtime":
            timer = measure_timer(cfg, opts.timer_floor_wakeups)
            on_event(f"timer floor: {timer_text(timer)}")
        logger = children["logger"] = start_child("logger", cfg, opts)
        on_event(f"started logger (pid {logger.pid}) on {cfg.bus}")
        deadline = time.monotonic() + opts.logger_ready_timeout_s
        while not ready_path.exists():
            check_interrupt()
            if reap(logger):
                raise _NodeFailedError("logger", f"logger exited with code {logger.returncode} "
                                  "before it was ready")
            if time.monotonic() > deadline:
                raise _NodeFailedError("logger", f"logger not ready after "
                                  f"{opts.logger_ready_timeout_s:g} s (no {ready_path}; "
                                  "--logger-timeout S gives it longer)")
            time.sleep(opts.poll_s)
        for name in controllers:
            check_interrupt()
            children[name] = start_child(name, cfg, opts)
        if controllers:
            on_event(f"started {', '.join(controllers)}")
        if cfg.external:
            on_event(f"waiting for external node(s) {', '.join(cfg.external)} on {cfg.bus}")
        plant = children["plant"] = start_child("plant", cfg, opts)
        on_event(f"started plant (pid {plant.pid}), {cfg.clock} clock, "
                 f"{cfg.duration_s:g} s of {cfg.scenario}")
        next_progress = time.monotonic()
        while True:
            check_interrupt()
            now = time.monotonic()
            if road_start is None and progress_path.exists():
                road_start = now
                for c in children.values():
                    if c.returncode is None:
                        c.cpu_at_road_start_s = proc_cpu_s(c.pid)
            if opts.schedule is not None and road_start is not None:
                opts.schedule.tick(now - road_start, control)
            if reap(plant):
                plant_exit = plant.end_wall_s
                for c in children.values():
                    if c.returncode is None:
                        c.cpu_at_plant_exit_s = proc_cpu_s(c.pid)
                if plant.returncode != 0:
                    raise _NodeFailedError("plant", f"plant exited with code {plant.returncode}")
                break
            for c in children.values():
                if c is not plant and reap(c) and c.name not in control.expected_exit:
                    raise _NodeFailedError(c.name, f"{c.name} exited with code {c.returncode} "
                                      "while the run was going")
            if now >= next_progress:
                got = read_progress(progress_path)
                sim_s = got[0] if got else sim_s
                on_progress(sim_s, cfg.duration_s, now - t_start)
                next_progress = now + opts.progress_interval_s
            time.sleep(opts.poll_s)
        got = read_progress(progress_path)
        sim_s = got[0] if got else sim_s
        on_progress(sim_s, cfg.duration_s, time.monotonic() - t_start)
        message = f"plant finished at simulated {sim_s:g} s"
        time.sleep(opts.tail_grace_s)
        if interrupted:
            status, message = "interrupted", "interrupted by signal after the plant finished"
    except _NodeFailedError as exc:
        status, message, failed = "crashed", str(exc), exc.node
    except (_InterruptedError, KeyboardInterrupt):
        status, message = "interrupted", "interrupted by signal; stopped all nodes"
    finally:
        if opts.schedule is not None:
            opts.schedule.finish(control)
        try:
            # A second signal while stopping SIGKILLs the children (see handler).
            others = [c for n, c in children.items() if n != "logger"]
            stop_children(others, opts.stop_timeout_s)
            if "logger" in children:
                stop_children([children["logger"]], max(opts.stop_timeout_s, 10.0))
        finally:
            for sig_num, old in old_handlers.items():
                signal.signal(sig_num, old)
            tidy_node_dir(out)
    outcome = RunOutcome(
        config=cfg, out_dir=out, status=status, message=message, children=children,
        road_start_wall_s=road_start, plant_exit_wall_s=plant_exit,
        sim_s=sim_s, start_wall_s=t_start,
        end_wall_s=time.monotonic(), failed_node=failed,
        orchestrator_cpu_s=time.process_time() - cpu0,
    )
    if status == "crashed" and failed is not None and failed in children:
        c = children[failed]
        outcome.message += f"\n--- {failed} stderr (last lines) ---\n{stderr_tail(c.stderr_path)}"
    return outcome


class _NodeFailedError(Exception):
    def __init__(self, node: str, text: str) -> None:
        super().__init__(text)
        self.node = node


def known_nodes() -> tuple[str, ...]:
    """All node names a run may contain."""
    return NODE_NAMES
