"""JSON schemas (``jsonschema`` encoding) of the MCAP topics, readable by Foxglove.

``/can/raw`` carries every frame as logged. ``data`` is a lower-case hex string of the
payload bytes (``"0a1b..."``, two characters a byte): compact, exact, and readable in
Foxglove's raw message panel. ``/can/<MessageName>`` carries one DBC message's physical
signal values (scaled, enumerations as their numbers) plus end-to-end status fields.
"""

from __future__ import annotations

import json
from typing import Any

RAW_TOPIC = "/can/raw"
RAW_SCHEMA_NAME = "fourwics.CanFrame"
DECODED_TOPIC_PREFIX = "/can/"

# End-to-end status fields added to every decoded message (names are part of the format).
E2E_FIELDS: dict[str, dict[str, Any]] = {
    "e2e_crc_ok": {
        "type": ["boolean", "null"],
        "description": "CRC of the frame matches (null: the message has no CRC).",
    },
    "e2e_counter_delta": {
        "type": ["integer", "null"],
        "description": (
            "AliveCounter step from the previous frame of this message on this channel, "
            "mod 16 (1 = in sequence, 0 = repeated, >1 = frames lost; null: first frame or "
            "no counter)."
        ),
    },
    "e2e_status": {
        "type": "string",
        "enum": ["ok", "first", "bad_crc", "out_of_range", "repeated", "skipped", "no_e2e"],
        "description": "Summary of the end-to-end checks of this frame.",
    },
}


def raw_schema() -> bytes:
    """The JSON schema of ``/can/raw`` messages."""
    schema = {
        "title": RAW_SCHEMA_NAME,
        "description": "One CAN frame as received by the logger.",
        "type": "object",
        "properties": {
            "id": {"type": "integer", "description": "Arbitration id (11 or 29 bit)."},
            "is_extended": {"type": "boolean", "description": "29-bit identifier."},
            "dlc": {"type": "integer", "description": "Data length code (bytes)."},
            "is_fd": {"type": "boolean", "description": "CAN FD frame (more than 8 bytes)."},
            "data": {
                "type": "string",
                "description": "Payload bytes as a lower-case hex string, 2 chars a byte.",
            },
            "channel": {
                "type": ["string", "integer", "null"],
                "description": "Bus/channel the frame was received on.",
            },
            "is_error_frame": {"type": "boolean"},
            "is_remote_frame": {"type": "boolean"},
        },
        "required": ["id", "is_extended", "dlc", "data"],
    }
    return json.dumps(schema).encode()


def message_schema(message: Any) -> bytes:
    """The JSON schema of ``/can/<name>`` for a cantools ``Message``.

    Each signal's description carries its unit, range, scale and comment.
    """
    props: dict[str, Any] = {}
    for sig in message.signals:
        unit = sig.unit or "-"
        parts = [f"[{unit}]"]
        if sig.minimum is not None or sig.maximum is not None:
            parts.append(f"range {sig.minimum}..{sig.maximum}")
        parts.append(f"scale {sig.scale} offset {sig.offset}")
        if sig.choices:
            parts.append(
                "values " + ", ".join(f"{int(k)}={v}" for k, v in sorted(sig.choices.items()))
            )
        if sig.comment:
            parts.append(str(sig.comment))
        props[sig.name] = {"type": "number", "description": "; ".join(parts)}
    props.update(E2E_FIELDS)
    schema = {
        "title": f"fourwics.{message.name}",
        "description": (message.comment or message.name)
        + f" (frame id 0x{message.frame_id:X}, cycle {message.cycle_time} ms)",
        "type": "object",
        "properties": props,
    }
    return json.dumps(schema).encode()


def raw_payload(
    arbitration_id: int,
    is_extended: bool,
    dlc: int,
    data: bytes,
    channel_json: str,
    is_error_frame: bool,
    is_remote_frame: bool,
    is_fd: bool = False,
) -> bytes:
    """Serialise one frame as a ``/can/raw`` JSON message.

    ``channel_json`` is ``json.dumps(channel)`` (callers cache it per channel).
    """
    # Formatted by hand (not json.dumps) because this runs once per frame.
    ext = "true" if is_extended else "false"
    err = "true" if is_error_frame else "false"
    rtr = "true" if is_remote_frame else "false"
    fd = "true" if is_fd else "false"
    return (
        f'{{"id":{arbitration_id},"is_extended":{ext},"dlc":{dlc},"data":"{data.hex()}",'
        f'"channel":{channel_json},"is_error_frame":{err},"is_remote_frame":{rtr},'
        f'"is_fd":{fd}}}'
    ).encode()
