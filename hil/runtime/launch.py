"""Start, await and stop node processes (used by the orchestrator and the process tests).

    proc = start_node("local_fr", cfg_path, ["--bus", spec], log_dir=out)
    wait_ready(proc, out / "local_fr.ready", timeout_s=20)
    ...
    code = stop_node(proc)

Each node writes ``OUT/<name>.ready`` once its bus is open (the logger's is
``OUT/logger.ready``) and ``OUT/<name>.stats.json`` (CPU time, counts) when it exits.
stdout/stderr go to ``LOG_DIR/<name>.stdout.log`` / ``<name>.stderr.log`` (files, not
pipes: a chatty node can never block on a full pipe).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path


class NodeStartError(RuntimeError):
    """A node exited or did not become ready in time; the message has its stderr tail."""


def node_command(name: str, config_path: str | Path | None,
                 extra_args: Sequence[str] = ()) -> list[str]:
    """The command line of a node: ``python -m hil.node NAME [--config FILE] ...``."""
    cmd = [sys.executable, "-m", "hil.node", name]
    if config_path is not None:
        cmd += ["--config", str(config_path)]
    return cmd + list(extra_args)


def start_node(name: str, config_path: str | Path | None, extra_args: Sequence[str] = (),
               *, log_dir: str | Path | None = None,
               env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    """Start node ``name`` as its own process (own process group, so Ctrl-C reaches only
    the parent, which then stops the nodes with SIGTERM)."""
    logs = Path(log_dir) if log_dir is not None else (
        Path(config_path).parent if config_path is not None else Path("."))
    logs.mkdir(parents=True, exist_ok=True)
    out = (logs / f"{name}.stdout.log").open("wb")
    err = (logs / f"{name}.stderr.log").open("wb")
    try:
        proc = subprocess.Popen(node_command(name, config_path, extra_args), stdout=out,
                                stderr=err, env={**os.environ, **(env or {})},
                                start_new_session=True)
    finally:
        out.close()
        err.close()
    proc.node_name = name  # type: ignore[attr-defined]
    proc.stderr_path = logs / f"{name}.stderr.log"  # type: ignore[attr-defined]
    return proc


def stderr_tail(proc: subprocess.Popen[bytes], lines: int = 15) -> str:
    """The last ``lines`` of a node's stderr log ('' if none)."""
    path = getattr(proc, "stderr_path", None)
    if path is None or not Path(path).exists():
        return ""
    return "\n".join(Path(path).read_text(errors="replace").splitlines()[-lines:])


def wait_ready(proc: subprocess.Popen[bytes], ready_file: str | Path,
               timeout_s: float = 30.0) -> None:
    """Wait until ``ready_file`` exists; raise :class:`NodeStartError` if the process exits
    first or the timeout passes."""
    path = Path(ready_file)
    deadline = time.monotonic() + timeout_s
    name = getattr(proc, "node_name", "node")
    while not path.exists():
        code = proc.poll()
        if code is not None:
            raise NodeStartError(f"{name} exited with code {code} before it was ready:\n"
                                 f"{stderr_tail(proc)}")
        if time.monotonic() > deadline:
            raise NodeStartError(f"{name} not ready after {timeout_s:g} s:\n{stderr_tail(proc)}")
        time.sleep(0.02)


def stop_node(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int:
    """SIGTERM, wait up to ``timeout_s``, then SIGKILL; returns the exit code."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):  # exited meanwhile
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)
    return int(proc.returncode)
