"""MCAP logging of CAN frames: writer, fast reader and a python-can plugin.

Layout of a log: topic ``/can/raw`` (every frame, JSON, payload as hex string), one
topic ``/can/<MessageName>`` per DBC message (physical signals + e2e status, JSON),
metadata record ``fourwics.run`` (run configuration + ``dbc_sha256``). Times are
integer ns: ``log_time`` = receive time, ``publish_time`` = send time when known.
"""

from hil.mcap_log.decoding import CodecFrameDecoder, DecodedFrame, FrameDecoder
from hil.mcap_log.reader import (
    FrameArrays,
    McapFormatError,
    RawFrame,
    iter_frames,
    read_frame_arrays,
    read_metadata,
)
from hil.mcap_log.schemas import RAW_TOPIC
from hil.mcap_log.writer import RUN_METADATA_NAME, McapCanWriter, WriterStats, seconds_to_ns

__all__ = [
    "RAW_TOPIC",
    "RUN_METADATA_NAME",
    "CodecFrameDecoder",
    "DecodedFrame",
    "FrameArrays",
    "FrameDecoder",
    "McapCanWriter",
    "McapFormatError",
    "RawFrame",
    "WriterStats",
    "iter_frames",
    "read_frame_arrays",
    "read_metadata",
    "seconds_to_ns",
]
