"""Reading CAN logs of any format through one interface (:class:`CanLog`)."""

from hil.logs.reader import (
    FORMATS,
    CanLog,
    LogError,
    LogFormat,
    LogInfo,
    apply_channel_map,
    log_channels,
    parse_channel_map,
    supported_suffixes,
)

__all__ = [
    "FORMATS",
    "CanLog",
    "LogError",
    "LogFormat",
    "LogInfo",
    "apply_channel_map",
    "log_channels",
    "parse_channel_map",
    "supported_suffixes",
]
