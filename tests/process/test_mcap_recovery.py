"""A writer killed by SIGKILL loses at most the chunk it was filling; the rest reads back."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk

from hil.mcap_log import McapFormatError, iter_frames, read_metadata

CHUNK_SIZE = 4096

CHILD = textwrap.dedent(
    """
    import sys, time
    from hil.mcap_log import McapCanWriter
    path, n, forever = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
    w = McapCanWriter(path, metadata={"run": "kill-test"}, chunk_size=int(sys.argv[4]),
                      flush_interval_s=1e6)
    i = 0
    while forever or i < n:
        w.write_frame(0x90, i.to_bytes(8, "little"), log_time_ns=1_000_000 + i * 1000)
        i += 1
        if i == n:
            print("written", flush=True)
    time.sleep(60)
    """
)


def _run_and_kill(path: Path, n: int, forever: bool) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(n), "1" if forever else "0", str(CHUNK_SIZE)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "written"
        if forever:
            time.sleep(0.3)  # let it keep writing, then kill it mid-run
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL


def _messages_in_complete_chunks(path: Path) -> list[int]:
    """Messages per chunk that the official mcap stream reader reads intact."""
    counts: list[int] = []
    with path.open("rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    counts.append(
                        sum(1 for r in breakup_chunk(record, validate_crc=True)
                            if type(r).__name__ == "Message")
                    )
        except Exception:  # the cut tail: everything before it was complete
            pass
    return counts


@pytest.mark.parametrize("forever", [False, True], ids=["killed-idle", "killed-writing"])
def test_sigkill_loses_at_most_the_open_chunk(tmp_path: Path, forever: bool) -> None:
    path = tmp_path / "killed.mcap"
    n = 3000
    _run_and_kill(path, n, forever)

    per_chunk = _messages_in_complete_chunks(path)
    assert len(per_chunk) >= 2
    frames = list(iter_frames(path, recover=True))
    # Every complete chunk is read, in order, nothing invented.
    assert len(frames) == sum(per_chunk)
    assert [int.from_bytes(f.data, "little") for f in frames] == list(range(len(frames)))
    if not forever:
        # n frames were handed to the writer: the loss is less than one chunk.
        assert 0 <= n - len(frames) <= max(per_chunk)
    else:
        assert len(frames) >= n - max(per_chunk)
    # The metadata record went to disk at start and survives.
    assert read_metadata(path)["fourwics.run"]["run"] == "kill-test"
    with pytest.raises(McapFormatError):
        list(iter_frames(path, recover=False))
