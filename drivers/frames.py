"""Building CAN frames (:class:`can.Message`) cheaply, for the frames of every bus cycle.

:class:`can.Message`'s constructor validates and converts every argument (about 1.5 µs);
the frames built every cycle (RPDOs, TPDOs, their per-receiver copies) have fields that are
valid by construction, so they are filled slot by slot instead: the same
:class:`can.Message`, with ``data`` a :class:`bytearray` as the constructor makes it.
"""

from __future__ import annotations

import can

# Message uses __slots__; creating it without __init__ skips its argument checks.
_new_message = can.Message.__new__


def data_frame(can_id: int, data: bytes | bytearray, timestamp_s: float = 0.0,
               channel: can.typechecking.Channel | None = None,
               is_rx: bool = True) -> can.Message:
    """A classic CAN data frame with an 11-bit ``can_id`` (not checked: the caller's ids are
    valid by construction) and up to 8 bytes of ``data`` (copied), at ``timestamp_s`` (s),
    as a receiver on ``channel`` gets it (``is_rx``)."""
    msg = _new_message(can.Message)
    msg.timestamp = timestamp_s
    msg.arbitration_id = can_id
    msg.is_extended_id = False
    msg.is_remote_frame = False
    msg.is_error_frame = False
    msg.channel = channel
    msg.data = bytearray(data)
    msg.dlc = len(data)
    msg.is_fd = False
    msg.is_rx = is_rx
    msg.bitrate_switch = False
    msg.error_state_indicator = False
    return msg


def copy_frame(msg: can.Message, timestamp_s: float, channel: can.typechecking.Channel | None,
               is_rx: bool) -> can.Message:
    """A copy of ``msg`` as a receiver gets it: its own data, this ``timestamp_s`` (s), the
    receiving bus's ``channel`` and ``is_rx``."""
    target = _new_message(can.Message)
    target.timestamp = timestamp_s
    target.arbitration_id = msg.arbitration_id
    target.is_extended_id = msg.is_extended_id
    target.is_remote_frame = msg.is_remote_frame
    target.is_error_frame = msg.is_error_frame
    target.channel = channel
    target.dlc = msg.dlc
    target.data = bytearray(msg.data)
    target.is_fd = msg.is_fd
    target.is_rx = is_rx
    target.bitrate_switch = msg.bitrate_switch
    target.error_state_indicator = msg.error_state_indicator
    return target
