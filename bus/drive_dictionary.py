"""A drive's object dictionary with its SDO server: ``canopen``'s ``LocalNode`` built from
``dbc/drive.eds``, fed the SDO requests from the plant's own loop (``Network.notify``, no
second reader on the bus) and answering through the plant's send path.

Writes are checked as a strict drive checks them (CiA 301 SDO abort codes): read-only objects
(0x06010002, by canopen), values outside the EDS limits (0x06090031 too high, 0x06090032 too
low), and the PDO objects as CiA 301 has them remapped: the mapping (16xxh/1Axxh) changes only
while its PDO is invalid (COB-ID bit 31) and, for an entry, while the count is 0 (0x06090030,
as CANopenNode answers); an entry names a mappable object of the right direction and size
(0x06040041); the count may not map more than 64 bits (0x06040042); a valid COB-ID is not
changed to another valid one, nor to a 29-bit one (0x06090030); transmission types 241–251 are
reserved (0x06090030). :meth:`pdo_error` says whether the PDOs are the layout the drive
supports (its EDS defaults), which it checks at NMT start. The drive's own values (statusword,
position, torque, mode display, rated torque, encoder resolution) are set locally with :meth:`set`.

A drive profile (``dbc/drive_profiles.py``) removes the objects that drive does not have (an
SDO to one is answered 0x06020000, no such object, by canopen's SDO server), narrows the
ranges it accepts (``highest``) and, where the drive takes only whole milliseconds in 60C2h,
refuses any other interpolation period (0x06090030). 1019h changes only while 1006h is 0
(CiA 301; 0x08000022 otherwise).
"""
from __future__ import annotations

import canopen
from canopen.sdo.exceptions import SdoAbortedError

from exohil.bus.eds import SendOnlyBus, eds_path, od_entry
from exohil.dbc.drive_objects import BITS, COB_ID_INVALID, PDOS, interpolation_period_s, rpdo_apply_accepts
from exohil.dbc.drive_profiles import PROFILES, DriveProfile

ABORT_CANNOT_MAP = 0x06040041
ABORT_PDO_TOO_LONG = 0x06040042
ABORT_INVALID_VALUE = 0x06090030
ABORT_TOO_HIGH = 0x06090031
ABORT_TOO_LOW = 0x06090032
ABORT_DEVICE_STATE = 0x08000022
COB_ID_29_BIT = 1 << 29
PDO_BITS = 64
COMMUNICATION = {comm: (message, mapping) for message, (comm, mapping, _) in PDOS.items()}
MAPPING = {mapping: (message, comm) for message, (comm, mapping, _) in PDOS.items()}


class DriveDictionary:
    def __init__(self, node_id: int, send, highest: dict | None = None, profile: DriveProfile = PROFILES["exohil"]):
        """``highest``: (index, subindex) -> the highest value this drive accepts, where it is
        below the EDS limit (a drive model or firmware that allows less); the profile's own
        limits apply too, the lower of the two."""
        self.profile = profile
        self.highest = dict(highest or {})
        for key, value in profile.highest.items():
            self.highest[key] = min(value, self.highest.get(key, value))
        self.network = canopen.Network(SendOnlyBus(send))
        self.node = self.network.create_node(node_id, str(eds_path()))
        for index in profile.absent:
            del self.node.object_dictionary[index]
        self.node._write_callbacks.clear()     # canopen's NMT slave would start its own heartbeat on 1017h
        self.node.add_write_callback(self._check_write)
        self.writes: list[tuple[int, int, int]] = []      # (index, subindex, value) accepted by SDO
        self.process: dict[tuple[int, int], int] = {}     # the drive's measured values (6041h, 6064h, ...)
        self.node.add_read_callback(self._read_process)

    def on_sdo_request(self, frame) -> None:
        """An SDO request frame (0x600 + node) from the bus."""
        self.network.notify(frame.arbitration_id, bytes(frame.data), frame.timestamp)

    def _check_write(self, index: int, subindex: int, od, data: bytes) -> None:
        value = od.decode_raw(data)
        if isinstance(value, int):
            highest = self.highest.get((index, subindex), od.max)
            if highest is not None and value > highest:
                raise SdoAbortedError(ABORT_TOO_HIGH)
            if od.min is not None and value < od.min:
                raise SdoAbortedError(ABORT_TOO_LOW)
            if index == 0x60C2:
                self._check_interpolation_write(subindex, value)
            if index == 0x1019 and self.get_or(0x1006, 0, 0) != 0:
                raise SdoAbortedError(ABORT_DEVICE_STATE)          # CiA 301: only while 1006h is 0
            if index in MAPPING:
                self._check_mapping_write(index, subindex, value)
            elif index in COMMUNICATION:
                self._check_communication_write(index, subindex, value)
            self.writes.append((index, subindex, value))

    def _check_interpolation_write(self, subindex: int, value: int) -> None:
        """A drive that takes only whole milliseconds refuses a period that is not one."""
        if not self.profile.interpolation_whole_ms:
            return
        mantissa, exponent = (value, self.get(0x60C2, 2)) if subindex == 1 else (self.get(0x60C2, 1), value)
        period_ms = 1000 * interpolation_period_s(mantissa, exponent)
        if subindex in (1, 2) and (period_ms < 1 - 1e-9 or abs(period_ms - round(period_ms)) > 1e-9):
            raise SdoAbortedError(ABORT_INVALID_VALUE)

    def has(self, index: int) -> bool:
        """Whether this drive has object ``index``."""
        return index in self.node.object_dictionary

    def get_or(self, index: int, subindex: int, default: int) -> int:
        """The object's value, or ``default`` where this drive does not have it."""
        return self.get(index, subindex) if self.has(index) else default

    def _check_mapping_write(self, index: int, subindex: int, value: int) -> None:
        message, comm = MAPPING[index]
        if not self.get(comm, 1) & COB_ID_INVALID or (subindex > 0 and self.get(index, 0) != 0):
            raise SdoAbortedError(ABORT_INVALID_VALUE)             # CiA 301: invalidate, count 0, then map
        if subindex > 0:
            if value and self._mapped_bits(message, value) is None:
                raise SdoAbortedError(ABORT_CANNOT_MAP)
            return
        bits = [self._mapped_bits(message, self.get(index, i)) for i in range(1, value + 1)]
        if None in bits:
            raise SdoAbortedError(ABORT_CANNOT_MAP)
        if sum(bits) > PDO_BITS:
            raise SdoAbortedError(ABORT_PDO_TOO_LONG)

    def _mapped_bits(self, message: str, entry: int) -> int | None:
        """The length of a mapping entry (bits), or None if this PDO cannot map it."""
        index, subindex, bits = entry >> 16, entry >> 8 & 0xFF, entry & 0xFF
        try:
            od = od_entry(self.node.object_dictionary, index, subindex)
        except KeyError:
            return None
        receive = message.startswith("R")
        direction = "w" in od.access_type if receive else od.access_type != "wo"
        if not od.pdo_mappable or not direction or BITS.get(od.data_type) != bits:
            return None
        return bits

    def _check_communication_write(self, index: int, subindex: int, value: int) -> None:
        if subindex == 1:
            current = self.get(index, 1)
            changes_valid = not current & COB_ID_INVALID and not value & COB_ID_INVALID
            if value & COB_ID_29_BIT or (changes_valid and (current ^ value) & 0x7FF):
                raise SdoAbortedError(ABORT_INVALID_VALUE)
        elif subindex == 2 and 241 <= value <= 251:
            raise SdoAbortedError(ABORT_INVALID_VALUE)

    def pdo_error(self, rpdo_apply: str) -> str | None:
        """Why the PDOs are not the layout this drive supports (its EDS defaults: the DBC's
        layout, transmission type 1, an RPDO type of the timing it emulates), or None."""
        eds = self.node.object_dictionary
        for message, (comm, mapping, _) in PDOS.items():
            cob_id = self.get(comm, 1)
            if cob_id & COB_ID_INVALID:
                return f"{message} {comm:04X}h:01 COB-ID 0x{cob_id:08X} is invalid (bit 31)"
            if cob_id & 0x7FF != eds[comm][1].default & 0x7FF:
                return f"{message} {comm:04X}h:01 COB-ID 0x{cob_id:X}: expected 0x{eds[comm][1].default & 0x7FF:X}"
            ttype = self.get(comm, 2)
            ok = rpdo_apply_accepts(rpdo_apply, ttype) if message.startswith("R") else ttype == 1
            if not ok:
                return f"{message} {comm:04X}h:02 transmission type {ttype} is not supported"
            count = self.get(mapping, 0)
            want = [eds[mapping][i].default for i in range(1, eds[mapping][0].default + 1)]
            got = [self.get(mapping, i) for i in range(1, count + 1)]
            if got != want:
                return (f"{message} mapping {mapping:04X}h is [{', '.join(f'0x{e:08X}' for e in got)}]: "
                        f"expected [{', '.join(f'0x{e:08X}' for e in want)}]")
        return None

    def get(self, index: int, subindex: int = 0) -> int:
        return od_entry(self.node.object_dictionary, index, subindex).decode_raw(self.node.get_data(index, subindex))

    def _read_process(self, index: int, subindex: int, od) -> int | None:
        return self.process.get((index, subindex))

    def set_process(self, index: int, subindex: int, value: int) -> None:
        """A value the drive measures (statusword, position, torque at a SYNC): kept as it is and
        encoded only when an SDO upload reads it, not at every SYNC (canopen's LocalNode read
        callback). The object must exist in the dictionary: an upload of an absent one aborts
        (0602 0000h) as before."""
        self.process[(index, subindex)] = value

    def set(self, index: int, subindex: int, value: int) -> None:
        """The drive's own value of an object (no SDO, no access check)."""
        entry = od_entry(self.node.object_dictionary, index, subindex)
        self.node.data_store.setdefault(index, {})[subindex] = entry.encode_raw(value)
