"""A drive's object dictionary with its SDO server: ``canopen``'s ``LocalNode`` built from
``dbc/drive.eds``, fed the SDO requests from the plant's own loop (``Network.notify``, no
second reader on the bus) and answering through the plant's send path.

Writes are checked as a strict drive checks them (CiA 301 SDO abort codes): read-only objects
(0x06010002, by canopen), values outside the EDS limits (0x06090031 too high, 0x06090032 too
low). The drive's own values (statusword, position, torque, mode display, rated torque, encoder
resolution) are set locally with :meth:`set`.
"""
from __future__ import annotations

import canopen
from canopen.sdo.exceptions import SdoAbortedError

from bus.eds import SendOnlyBus, eds_path, od_entry

ABORT_TOO_HIGH = 0x06090031
ABORT_TOO_LOW = 0x06090032


class DriveDictionary:
    def __init__(self, node_id: int, send, highest: dict | None = None):
        """``highest``: (index, subindex) -> the highest value this drive accepts, where it is
        below the EDS limit (a drive model or firmware that allows less)."""
        self.highest = highest or {}
        self.network = canopen.Network(SendOnlyBus(send))
        self.node = self.network.create_node(node_id, str(eds_path()))
        self.node._write_callbacks.clear()     # canopen's NMT slave would start its own heartbeat on 1017h
        self.node.add_write_callback(self._check_limits)
        self.sdo_rx_id = 0x600 + node_id
        self.writes: list[tuple[int, int, int]] = []      # (index, subindex, value) accepted by SDO

    def on_sdo_request(self, frame) -> None:
        """An SDO request frame (0x600 + node) from the bus."""
        self.network.notify(frame.arbitration_id, bytes(frame.data), frame.timestamp)

    def _check_limits(self, index: int, subindex: int, od, data: bytes) -> None:
        value = od.decode_raw(data)
        if isinstance(value, int):
            highest = self.highest.get((index, subindex), od.max)
            if highest is not None and value > highest:
                raise SdoAbortedError(ABORT_TOO_HIGH)
            if od.min is not None and value < od.min:
                raise SdoAbortedError(ABORT_TOO_LOW)
            self.writes.append((index, subindex, value))

    def get(self, index: int, subindex: int = 0) -> int:
        return od_entry(self.node.object_dictionary, index, subindex).decode_raw(self.node.get_data(index, subindex))

    def set(self, index: int, subindex: int, value: int) -> None:
        """The drive's own value of an object (no SDO, no access check)."""
        entry = od_entry(self.node.object_dictionary, index, subindex)
        self.node.data_store.setdefault(index, {})[subindex] = entry.encode_raw(value)
