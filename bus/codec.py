"""The DBC codec: the one place that turns signal dictionaries into CAN frames and back, through
cantools and ``dbc/exohil.dbc`` (loaded once, ``strict=True``). No hand-packed bytes anywhere:
the per-cycle messages go through packers compiled from cantools' parsed database at load
(``bus/packers.py``, bit for bit cantools' encoding, which handles every case they do not).

Error frames, remote (RTR) frames, extended-ID frames, frames that the DBC does not know, and
frames whose length differs from the DBC's are counted by kind and ignored (``decode`` returns
``None``), never fatal. The flags are checked before the ID, so an RTR on 0x080 is not a SYNC.
A SYNC without its counter (DLC 0, what a master with 1019h = 0 sends) decodes with no signals.
"""
from __future__ import annotations

from collections import Counter
from importlib import resources

import can
import cantools

from exohil.bus.packers import compile_database

DBC_FILE = "exohil.dbc"


def load_database():
    """The project's DBC as a cantools database (strict)."""
    text = resources.files("exohil.dbc").joinpath(DBC_FILE).read_text()
    return cantools.database.load_string(text, database_format="dbc", strict=True)


class Codec:
    def __init__(self, database=None):
        self.db = database or load_database()
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._by_name = {m.name: m for m in self.db.messages}
        self._packers = compile_database(self.db)
        self._encoders = {name: p.encode for name, p in self._packers.items()}
        self._decoders = {m.frame_id: self._packers[m.name].decode if m.name in self._packers
                          else (lambda data, m=m: m.decode(data, decode_choices=False, scaling=True))
                          for m in self.db.messages}
        self.ignored = Counter()          # "error_frame" / "rtr" / "extended_id" / "unknown_id" / "wrong_dlc" -> count

    def message(self, name: str):
        return self._by_name[name]

    def encode(self, name: str, signals: dict | None = None) -> can.Message:
        """A frame of message ``name`` with ``signals`` (physical values; choices by name or value)."""
        m = self._by_name[name]
        if not m.signals:
            data = b""
        else:
            encoder = self._encoders.get(name)
            data = encoder(signals or {}) if encoder else m.encode(signals or {}, strict=True)
        return can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False)

    def sync(self, counter: int | None) -> can.Message:
        """A SYNC carrying ``counter``, or without data for ``None`` (CiA 301: 1019h = 0)."""
        if counter is None:
            return can.Message(arbitration_id=self._by_name["SYNC"].frame_id, data=b"", is_extended_id=False)
        return self.encode("SYNC", {"SyncCounter": counter})

    def decode(self, frame: can.Message) -> tuple[str, dict] | None:
        """(message name, {signal: value}) or ``None`` for an unknown ID or a wrong DLC (counted).
        Choice signals decode to their numeric value."""
        if frame.is_error_frame:
            self.ignored["error_frame"] += 1
            return None
        if frame.is_remote_frame:             # RTR: no data; never decoded as the data frame of its ID
            self.ignored["rtr"] += 1
            return None
        if frame.is_extended_id:
            self.ignored["extended_id"] += 1
            return None
        m = self._by_id.get(frame.arbitration_id)
        if m is None:
            self.ignored["unknown_id"] += 1
            return None
        if len(frame.data) != m.length:
            if m.name == "SYNC" and not frame.data:        # CiA 301: a SYNC without counter (1019h = 0)
                return m.name, {}
            self.ignored["wrong_dlc"] += 1
            return None
        values = self._decoders[m.frame_id](bytes(frame.data)) if m.signals else {}
        return m.name, values

    @property
    def ignored_total(self) -> int:
        return sum(self.ignored.values())
