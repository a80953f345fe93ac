"""Start, await and stop node processes (used by the orchestrator and the process tests).

    proc = start_node("local_fr", cfg_path, ["--bus", spec], log_dir=out)
    wait_ready(proc, out / "local_fr.ready", timeout_s=20)
    ...
    code = stop_node(proc)

Each node writes ``OUT/<name>.ready`` once its bus is open (the logger's is
``OUT/logger.ready``) and ``OUT/<name>.stats.json`` (CPU time, counts) when it exits.
stdout and stderr both go to ``LOG_DIR/<name>.log`` (a file, not a pipe: a chatty node
can never block on a full pipe).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

_PR_SET_PDEATHSIG = 1  # prctl option: signal to the child when its parent dies


class NodeStartError(RuntimeError):
    """A node exited or did not become ready in time; the message has its stderr tail."""


def node_command(name: str, config_path: str | Path | None,
                 extra_args: Sequence[str] = ()) -> list[str]:
    """The command line of a node: ``fourwics node NAME [--config FILE] ...`` (run as
    ``python -m hil.cli``: this interpreter, also without the console script)."""
    cmd = [sys.executable, "-m", "hil.cli", "node", name]
    if config_path is not None:
        cmd += ["--config", str(config_path)]
    return cmd + list(extra_args)


def log_path(name: str, log_dir: str | Path) -> Path:
    """The log file of process ``name`` in ``log_dir`` (stdout and stderr)."""
    return Path(log_dir) / f"{name}.log"


def _child_setup() -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def spawn(name: str, argv: Sequence[str], log_dir: str | Path,
          env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    """The one process launcher: ``argv`` in its own session (Ctrl-C reaches only the
    parent, which stops the children with SIGTERM), SIGTERM to the child if the parent
    dies (``PR_SET_PDEATHSIG``, Linux), no stdin, stdout and stderr to :func:`log_path`."""
    path = log_path(name, log_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    full_env = {**os.environ, **(env or {}), "PYTHONUNBUFFERED": "1"}
    with path.open("wb") as log:
        proc = subprocess.Popen(  # noqa: S603 - our own interpreter and module
            list(argv), stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
            env=full_env, start_new_session=True, preexec_fn=_child_setup, close_fds=True)
    proc.node_name = name  # type: ignore[attr-defined]
    proc.stderr_path = path  # type: ignore[attr-defined]
    return proc


def start_node(name: str, config_path: str | Path | None, extra_args: Sequence[str] = (),
               *, log_dir: str | Path | None = None,
               env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    """Start node ``name`` as its own process (:func:`spawn`); logs go to ``log_dir``
    (default: the configuration's directory)."""
    logs = Path(log_dir) if log_dir is not None else (
        Path(config_path).parent if config_path is not None else Path("."))
    return spawn(name, node_command(name, config_path, extra_args), logs, env)


def stderr_tail(proc: subprocess.Popen[bytes], lines: int = 15) -> str:
    """The last ``lines`` of a node's log ('' if none)."""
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
