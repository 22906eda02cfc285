"""Small frame helpers for code outside bus/ that must not talk to python-can itself."""
from __future__ import annotations

import can


def with_data(frame: can.Message, data: bytes) -> can.Message:
    """A copy of ``frame`` (same ID and flags) carrying ``data``; its DLC follows the data."""
    return can.Message(arbitration_id=frame.arbitration_id, data=bytes(data), is_extended_id=frame.is_extended_id)


def raw_frame(arbitration_id: int, data: bytes = b"") -> can.Message:
    """A standard-ID data frame with any payload (a spoof, a babbling node)."""
    return can.Message(arbitration_id=arbitration_id, data=bytes(data), is_extended_id=False)


def remote_frame(arbitration_id: int, dlc: int = 0) -> can.Message:
    """A standard-ID remote (RTR) frame."""
    return can.Message(arbitration_id=arbitration_id, is_remote_frame=True, dlc=dlc, is_extended_id=False)
