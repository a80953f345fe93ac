"""Progress (tqdm) shows on a terminal and stays silent when stderr is not a TTY."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios

from hil.cli.progress import StatusLine, progress_bar

SCRIPT = """
from hil.cli.progress import progress_bar, StatusLine
with progress_bar(3, "steps", "step") as bar:
    for _ in range(3):
        bar.update(1)
line = StatusLine("node x")
line.show("RUNNING, rx 5")
line.close()
"""


def _run(on_tty: bool) -> bytes:
    if not on_tty:
        res = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, timeout=60,
                             check=True)
        return res.stderr
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT], stderr=slave,
                            stdout=subprocess.DEVNULL)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(60)
    os.close(master)
    return b"".join(chunks)


def test_progress_on_a_terminal() -> None:
    out = _run(on_tty=True)
    assert b"steps" in out and b"/3 [" in out  # tqdm throttles: maybe only 0/3 drawn
    assert b"node x: RUNNING, rx 5" in out


def test_silent_off_a_terminal() -> None:
    assert _run(on_tty=False) == b""
    assert progress_bar(3, "x").disable  # pytest captures stderr: not a TTY
    assert not StatusLine("x").enabled
