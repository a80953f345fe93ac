"""A PEAK ``.trc`` (version 2.1) writer that keeps CAN FD frames.

python-can's :class:`can.TRCWriter` drops CAN FD frames with a warning; its reader
parses them (types ``FD``, ``FB``: FD with bit rate switch). This writer adds those
lines, with the DLC code in the ``L`` column as PEAK tools write it, and leaves classic
frames to python-can.
"""

from __future__ import annotations

import can
from can.util import channel2int, len2dlc

# PEAK TRC 2.1 message types: CAN FD without / with bit rate switch
FD_TYPE = {False: "FD", True: "FB"}


class FdTrcWriter(can.TRCWriter):
    """:class:`can.TRCWriter` that writes CAN FD frames too (never drops one)."""

    def on_message_received(self, msg: can.Message) -> None:
        if not msg.is_fd or msg.is_error_frame or msg.is_remote_frame:
            super().on_message_received(msg)
            return
        if self.first_timestamp is None:
            self.first_timestamp = msg.timestamp
        channel = channel2int(msg.channel)
        channel = self.channel if channel is None else channel + 1  # TRC buses count from 1
        arb_id = f"{msg.arbitration_id:07X}" if msg.is_extended_id else f"{msg.arbitration_id:04X}"
        data = " ".join(f"{b:02X}" for b in msg.data)
        line = (f"{self.msgnr:>7} {(msg.timestamp - self.first_timestamp) * 1000:13.3f} "
                f"{FD_TYPE[bool(msg.bitrate_switch)]} {channel:>2} {arb_id:>8} "
                f"{'Rx' if msg.is_rx else 'Tx':>2} -  {len2dlc(len(msg.data)):<4} {data}")
        self.msgnr += 1
        self.log_event(line, msg.timestamp)
