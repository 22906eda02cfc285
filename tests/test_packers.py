"""The codec's compiled packers (bus/packers.py) against cantools, the authority: every message
of the DBC, random values over each signal's whole range and its ends, random payloads, and the
cases the packers hand back to cantools (its error, its exception class)."""
import random

import cantools
import pytest

from exohil.bus.codec import Codec, load_database
from exohil.bus.packers import Packer, compilable, compile_database

DB = load_database()
MESSAGES = [m for m in DB.messages if m.signals]


def test_every_message_of_the_dbc_is_compiled():
    assert {m.name for m in MESSAGES} <= set(compile_database(DB))


def random_value(signal, rng):
    """A physical value in [minimum, maximum]: a raw integer scaled, the ends included."""
    lo = round((signal.minimum - signal.offset) / signal.scale)
    hi = round((signal.maximum - signal.offset) / signal.scale)
    raw = rng.choice((lo, hi, rng.randint(lo, hi), rng.randint(lo, hi)))
    value = raw * signal.scale + signal.offset
    return rng.choice((value, float(value))) if signal.scale == 1 else value


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_encode_and_decode_are_bit_for_bit_cantools(message):
    rng = random.Random(message.frame_id)
    packer = Packer(message)
    for _ in range(400):
        values = {s.name: random_value(s, rng) for s in message.signals}
        expected = message.encode(values, strict=True)
        assert packer.encode(values) == expected, values
        assert packer.decode(expected) == message.decode(expected, decode_choices=False)
        payload = bytes(rng.getrandbits(8) for _ in range(message.length))
        decoded = packer.decode(payload)
        assert decoded == message.decode(payload, decode_choices=False)
        assert [type(v) for v in decoded.values()] == [type(v) for v in message.decode(payload, decode_choices=False).values()]


def test_values_off_the_grid_round_as_cantools_rounds():
    m = DB.get_message_by_name("DIAG_Disturbance")
    packer = Packer(m)
    rng = random.Random(7)
    for _ in range(2000):
        values = {"DiagDHatHip": rng.uniform(-327.68, 327.67), "DiagDHatKnee": rng.choice((0.005, -0.005, 0.015, 1e-9)),
                  "DiagCycle": rng.randint(0, 2 ** 32 - 1)}
        assert packer.encode(values) == m.encode(values, strict=True)


def test_choice_names_encode_as_cantools_does():
    m = DB.get_message_by_name("NMT")
    for name in m.get_signal_by_name("NmtCommand").choices.values():
        values = {"NmtCommand": str(name), "NmtNodeId": 1}
        assert Packer(m).encode(values) == m.encode(values, strict=True)


@pytest.mark.parametrize("values", [
    {"Controlword_Hip": 15},                                          # a signal missing
    {"Controlword_Hip": 15, "TargetTorque_Hip": 0, "Other": 1},       # one too many
    {"Controlword_Hip": 15, "TargetTorque_Hip": 40000},               # above the maximum
    {"Controlword_Hip": -1, "TargetTorque_Hip": 0},                   # below the minimum
    {"Controlword_Hip": "NoSuchCommand", "TargetTorque_Hip": 0},      # a choice cantools does not know
    {"Controlword_Hip": 15, "TargetTorque_Hip": float("nan")},
])
def test_what_cantools_refuses_fails_with_cantools_own_error(values):
    m = DB.get_message_by_name("RPDO1_Hip")
    with pytest.raises(Exception) as theirs:
        m.encode(values, strict=True)
    with pytest.raises(Exception) as ours:
        Packer(m).encode(values)
    assert type(ours.value) is type(theirs.value) and str(ours.value) == str(theirs.value)


def test_a_big_endian_or_float_message_is_left_to_cantools():
    db = cantools.database.load_string(
        'VERSION ""\nBU_: A\nBO_ 1 M: 8 A\n SG_ S : 7|16@0+ (1,0) [0|65535] "" A\n'
        'BO_ 2 F: 4 A\n SG_ G : 0|32@1- (1,0) [0|0] "" A\nSIG_VALTYPE_ 2 G : 1;\n', strict=True)
    assert not compilable(db.get_message_by_name("M")) and not compilable(db.get_message_by_name("F"))
    codec = Codec(db)
    assert codec.decode(codec.encode("M", {"S": 0x1234}))[1] == {"S": 0x1234}
    assert bytes(codec.encode("M", {"S": 0x1234}).data) == db.get_message_by_name("M").encode({"S": 0x1234})
