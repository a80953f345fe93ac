"""python-can file-format plugin: ``.mcap`` for ``can.Logger``, ``can.LogReader`` and
``python -m can.logger -f run.mcap``.

Registered through the ``can.io.message_writer`` / ``can.io.message_reader`` entry
points (pyproject.toml). python-can calls ``MCAPWriter(file=path, append=..., **kwargs)``
and ``MCAPReader(file=path, **kwargs)``.
"""

from __future__ import annotations

import os
from collections.abc import Generator
from pathlib import Path
from typing import Any

import can
from can.io.generic import MessageReader, SizedMessageWriter

from hil.mcap_log.decoding import CodecFrameDecoder
from hil.mcap_log.reader import iter_frames
from hil.mcap_log.writer import McapCanWriter


def _as_path(file: Any) -> Path:
    if isinstance(file, str | os.PathLike):
        return Path(file)
    raise ValueError("the MCAP plugin needs a file path, not an open file object")


class MCAPWriter(SizedMessageWriter):
    """Log received messages to MCAP (python-can ``Listener``).

    :param file: output path.
    :param append: not supported by MCAP (a file has one footer); True raises ValueError.
    :param decode: also write the decoded ``/can/<Message>`` topics (project codec).
    :param metadata: run configuration (str to str) for the ``fourwics.run`` record.
    Further keyword arguments go to :class:`McapCanWriter` (chunk_size, compression, ...).
    """

    def __init__(
        self,
        file: Any,
        append: bool = False,
        *,
        decode: bool = True,
        metadata: dict[str, str] | None = None,
        **kwargs: Any,
    ) -> None:
        if append:
            raise ValueError("MCAP logs cannot be appended to; write a new file")
        self._writer = McapCanWriter(
            _as_path(file),
            metadata=metadata,
            decoder=CodecFrameDecoder() if decode else None,
            **kwargs,
        )

    def on_message_received(self, msg: can.Message) -> None:
        self._writer.write_message(msg)

    def file_size(self) -> int:
        """Bytes written to disk so far (completed chunks)."""
        return self._writer.path.stat().st_size

    def stop(self) -> None:
        """Finish and close the file (idempotent)."""
        self._writer.close()

    @property
    def writer(self) -> McapCanWriter:
        """The underlying :class:`McapCanWriter` (stats, path)."""
        return self._writer


class MCAPReader(MessageReader):
    """Iterate the ``/can/raw`` frames of an MCAP log as ``can.Message`` objects.

    ``timestamp`` is the log (receive) time in float seconds. A log whose writer was
    killed is read up to its last complete chunk.
    """

    def __init__(self, file: Any, **kwargs: Any) -> None:
        self._path = _as_path(file)
        if not self._path.is_file():
            raise FileNotFoundError(f"no such MCAP file: {self._path}")
        self._iterators: list[Generator[Any, None, None]] = []

    def __iter__(self) -> Generator[can.Message, None, None]:
        frames = iter_frames(self._path)
        self._iterators.append(frames)
        for fr in frames:
            yield can.Message(
                timestamp=fr.log_time_ns / 1_000_000_000,
                arbitration_id=fr.arbitration_id,
                is_extended_id=fr.is_extended,
                is_remote_frame=fr.is_remote_frame,
                is_error_frame=fr.is_error_frame,
                dlc=fr.dlc,
                data=fr.data,
                channel=fr.channel,
                is_fd=len(fr.data) > 8,
                bitrate_switch=len(fr.data) > 8,
                check=False,
            )

    def stop(self) -> None:
        """Close any iteration in progress."""
        for it in self._iterators:
            it.close()
        self._iterators.clear()
