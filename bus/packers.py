"""The DBC's messages compiled into integer packers when the database loads: the codec's fast
path, bit for bit what cantools encodes and decodes (``tests/test_packers.py`` checks every
message on random values and on every signal's range ends).

cantools stays the authority: the packers are built from its parsed database, use its
conversion objects for scaling (so the rounding is its rounding), and hand every case that is
not plainly valid back to it: a missing or extra signal, a value outside [minimum, maximum], a
raw value that does not fit its bits, a choice name it does not know. The fast path therefore
never accepts what cantools would refuse, and the error raised is cantools' own.

A message is compiled when all its signals are little-endian integer fields and it is not
multiplexed (true of every message of ``dbc/exohil.dbc``); any other message is left to cantools.
Measured (``exohil bench``, "codec"): 1-3 µs per frame against 12-40 µs through cantools.
"""
from __future__ import annotations

from cantools.database.conversion import IdentityConversion, NamedSignalConversion


def compilable(message) -> bool:
    """Can this cantools message be packed as one little-endian integer?"""
    return (not message.is_multiplexed() and not message.is_container
            and all(s.byte_order == "little_endian" and not s.conversion.is_float for s in message.signals))


def _numeric(conversion):
    """The conversion a number goes through (a choice signal's underlying one); None: identity."""
    inner = conversion._conversion if isinstance(conversion, NamedSignalConversion) else conversion
    return None if isinstance(inner, IdentityConversion) else inner


class Packer:
    """``encode(values) -> bytes`` and ``decode(data) -> dict`` of one message, as cantools'
    ``Message.encode(values, strict=True)`` and ``Message.decode(data, decode_choices=False)``."""

    def __init__(self, message):
        if not compilable(message):
            raise ValueError(f"message {message.name}: not a little-endian integer layout")
        self.message = message
        self.length = message.length
        self.count = len(message.signals)
        self.fields = []          # encode: name, start, length, signed, numeric conversion, named, min, max, choices
        self.unpack = []          # decode: name, start, mask, sign bit (0: unsigned), numeric conversion
        for s in message.signals:
            conversion = s.conversion
            tolerance = abs(conversion.scale) * 1e-6          # cantools' range check allows this much
            lo = None if s.minimum is None else s.minimum - tolerance
            hi = None if s.maximum is None else s.maximum + tolerance
            low_raw = -(1 << (s.length - 1)) if s.is_signed else 0
            high_raw = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
            self.fields.append((s.name, s.start, (1 << s.length) - 1, low_raw, high_raw, _numeric(conversion),
                                conversion if conversion.choices else None, lo, hi, conversion.choices or None))
            self.unpack.append((s.name, s.start, (1 << s.length) - 1, (1 << (s.length - 1)) if s.is_signed else 0,
                                _numeric(conversion)))

    def encode(self, values: dict) -> bytes:
        if len(values) != self.count:
            return self.message.encode(values, strict=True)       # cantools says what is missing or extra
        word = 0
        for name, start, mask, low_raw, high_raw, numeric, named, lo, hi, choices in self.fields:
            try:
                value = values[name]
            except KeyError:
                return self.message.encode(values, strict=True)
            if isinstance(value, str):
                if named is None:
                    return self.message.encode(values, strict=True)
                try:
                    raw = named.choice_to_number(value)
                except KeyError:
                    return self.message.encode(values, strict=True)
            elif isinstance(value, (int, float)):            # as cantools: bool and float subclasses too
                raw = round(value) if numeric is None else numeric.numeric_scaled_to_raw(value)
                if not (choices is not None and raw in choices) and (
                        (lo is not None and value < lo) or (hi is not None and value > hi)):
                    return self.message.encode(values, strict=True)
            else:                                                 # numpy integers, NamedSignalValue, ...
                return self.message.encode(values, strict=True)
            if not low_raw <= raw <= high_raw:
                return self.message.encode(values, strict=True)
            word |= (raw & mask) << start
        return word.to_bytes(self.length, "little")

    def decode(self, data: bytes) -> dict:
        word = int.from_bytes(data, "little")
        out = {}
        for name, start, mask, sign, numeric in self.unpack:
            raw = (word >> start) & mask
            if sign and raw & sign:
                raw -= mask + 1
            out[name] = raw if numeric is None else numeric.raw_to_scaled(raw, False)
        return out


def compile_database(database) -> dict[str, Packer]:
    """The packers of every compilable message, by name."""
    return {m.name: Packer(m) for m in database.messages if compilable(m)}
