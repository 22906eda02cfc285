"""Small frame helpers for code outside bus/ that must not talk to python-can itself."""
from __future__ import annotations

import can


def with_data(frame: can.Message, data: bytes) -> can.Message:
    """A copy of ``frame`` (same ID and flags) carrying ``data``; its DLC follows the data."""
    return can.Message(arbitration_id=frame.arbitration_id, data=bytes(data), is_extended_id=frame.is_extended_id)
