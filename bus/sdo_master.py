"""The firmware's SDO client: ``canopen``'s ``RemoteNode`` per drive (with ``dbc/drive.eds``)
on the firmware's own bus. The firmware's loop keeps reading the bus and hands the SDO
responses (0x580 + node) to :meth:`on_frame`; the transfers themselves, which block until their
response, run in a worker thread (:meth:`start`), so there is one reader of the bus and the
heartbeat keeps going while the drives are configured."""
from __future__ import annotations

import threading

import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from exohil.bus.eds import SendOnlyBus, eds_path, od_entry

ABORT_TEXT = {0x06010000: "unsupported access", 0x06040041: "cannot be mapped to this PDO",
              0x06040042: "mapping exceeds the PDO length", 0x06010001: "write-only object", 0x06010002: "read-only object", 0x06020000: "no such object",
              0x06070010: "wrong length", 0x06090011: "no such subindex", 0x06090030: "value out of range",
              0x06090031: "value too high", 0x06090032: "value too low", 0x08000000: "general error",
              0x08000020: "cannot be stored now", 0x08000022: "not in this device state"}


class SdoError(Exception):
    """An SDO transfer that failed: one line naming node, object and the abort code or timeout.
    ``code``: the SDO abort code (CiA 301), None for a timeout or an object not in the EDS."""

    def __init__(self, message: str, code: int | None = None):
        super().__init__(message)
        self.code = code


class SdoMaster:
    def __init__(self, send, node_ids, timeout_s: float = 0.5):
        self.network = canopen.Network(SendOnlyBus(send))
        self.nodes = {n: self.network.add_node(n, str(eds_path())) for n in node_ids}
        for node in self.nodes.values():
            node.sdo.RESPONSE_TIMEOUT = timeout_s
        self.response_ids = {0x580 + n for n in node_ids}
        self.transfers = 0
        self.error: str | None = None
        self.results: dict = {}
        self._thread: threading.Thread | None = None

    def on_frame(self, frame) -> bool:
        """Hand an SDO response to the client; True if it was one."""
        if frame.arbitration_id in self.response_ids and not frame.is_remote_frame:
            self.network.notify(frame.arbitration_id, bytes(frame.data), frame.timestamp)
            return True
        return False

    def read(self, node_id: int, index: int, subindex: int = 0) -> int:
        self.transfers += 1
        node = self.nodes[node_id]
        try:
            return od_entry(node.object_dictionary, index, subindex).decode_raw(node.sdo.upload(index, subindex))
        except KeyError:
            raise SdoError(f"node {node_id}: SDO read {index:04X}h:{subindex:02X} failed: not in dbc/drive.eds") from None
        except (SdoAbortedError, SdoCommunicationError) as err:
            raise SdoError(f"node {node_id}: SDO read {index:04X}h:{subindex:02X} failed: {describe(err)}",
                           abort_code(err)) from None

    def write(self, node_id: int, index: int, subindex: int, value: int) -> None:
        self.transfers += 1
        node = self.nodes[node_id]
        try:
            node.sdo.download(index, subindex, od_entry(node.object_dictionary, index, subindex).encode_raw(value))
        except KeyError:
            raise SdoError(f"node {node_id}: SDO write {index:04X}h:{subindex:02X} = {value} refused: "
                           f"not in dbc/drive.eds") from None
        except (SdoAbortedError, SdoCommunicationError) as err:
            raise SdoError(f"node {node_id}: SDO write {index:04X}h:{subindex:02X} = {value} refused: "
                           f"{describe(err)}", abort_code(err)) from None

    def start(self, job, errors=()) -> None:
        """Run ``job(self)`` in the worker thread; its return value lands in ``results``, an
        :class:`SdoError` (or one of ``errors``) in ``error``."""
        def work():
            try:
                self.results = job(self) or {}
            except (SdoError, *errors) as err:
                self.error = str(err)
        self._thread = threading.Thread(target=work, name="sdo-master", daemon=True)
        self._thread.start()

    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()


def abort_code(err: Exception) -> int | None:
    return err.code if isinstance(err, SdoAbortedError) else None


def describe(err: Exception) -> str:
    if isinstance(err, SdoAbortedError):
        return f"abort 0x{err.code:08X} ({ABORT_TEXT.get(err.code, 'see CiA 301')})"
    return f"no response ({err})"
