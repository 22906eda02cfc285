"""The description language and its integer semantics (firmware/arith/), checked against exact
rational arithmetic; the float and fixed models of the controller step against each other."""
import math
import random
from fractions import Fraction

import pytest

from exohil.firmware.arith.emit_python import compile_step, python_source
from exohil.firmware.arith.program import INT32_MAX, Builder, ProgramError, check_int64
from exohil.firmware.qformats import GUARD_BITS, SIGNALS, FormatError


def tiny(expr, fmt="acceleration", consts=(("k", "k_x1", 123.456),), inputs=(("x", "angle"), ("w", "rate"))):
    b = Builder("tiny")
    for name, f, v in consts:
        b.const(name, f, v)
    for name, f in inputs:
        b.input(name, f)
    b.let("t", fmt, expr)
    b.output("t")
    return b.build()


def round_half_up(x: Fraction) -> int:
    return math.floor(x + Fraction(1, 2))


@pytest.mark.parametrize("expr, why", [
    ("k*x*w", "a product must be of two names"),
    ("2*x", "a product must be of two names"),
    ("x / w", "is not a name"),
    ("sqrt(x)", "unknown function 'sqrt'"),
    ("x + nope", "'nope' is not defined"),
    ("x +", "not an expression"),
])
def test_the_language_refuses_what_it_cannot_narrow_in_one_line(expr, why):
    with pytest.raises(ProgramError, match=why) as err:
        tiny(expr)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("name", ["C", "int", "if", "_x", "K_gain", "state"])
def test_names_the_generated_code_needs_are_refused(name):
    b = Builder("n")
    b.input("x", "angle")
    with pytest.raises(ProgramError, match="expected an identifier that is not a Python or C keyword"):
        b.let(name, "angle", "x")
    with pytest.raises(ProgramError, match="expected an identifier"):
        b.input(name, "angle")


def test_a_name_first_assigned_in_a_when_block_is_not_defined_after_it():
    b = Builder("w")
    b.input("x", "angle")
    b.input("y", "angle")
    b.let("kept", "angle", "x")
    with b.when("x != y"):
        b.let("kept", "angle", "y")         # reassigning an outer name is what the block is for
        b.let("inner", "angle", "x - y")
    b.let("after", "angle", "kept")
    with pytest.raises(ProgramError, match="'inner' is not defined before use"):
        b.let("bad", "angle", "inner")


def test_state_is_given_a_next_value_not_assigned():
    b = Builder("s")
    b.input("x", "angle")
    b.state("z", "angle")
    with pytest.raises(ProgramError, match="a state variable is not assigned"):
        b.let("z", "angle", "x")


def test_a_single_product_rounds_half_up_straight_to_the_target():
    program = tiny("k*x")
    step = compile_step(program, "fixed")
    k_raw = program.raw_constant("k")
    rng = random.Random(3)
    for x in [rng.randint(-2 ** 31, 2 ** 31 - 1) for _ in range(500)] + [0, 1, -1, 2 ** 20 + 7]:
        exact = Fraction(k_raw * x, 2 ** (16 + 28 - 18))          # Q16 · Q28 → Q18
        expected = max(-2 ** 31, min(INT32_MAX, round_half_up(exact)))
        assert step([], [0], (x, 0)) == (expected,)


def test_a_sum_of_finer_terms_uses_the_guard_bits_then_rounds_once_more():
    program = tiny("k*x - w", consts=(("k", "k_x1", 17.3),))
    step = compile_step(program, "fixed")
    k_raw = program.raw_constant("k")
    fa = SIGNALS["acceleration"].frac + GUARD_BITS
    rng = random.Random(4)
    for _ in range(500):
        x, w = rng.randint(-2 ** 30, 2 ** 30), rng.randint(-2 ** 30, 2 ** 30)
        term = round_half_up(Fraction(k_raw * x, 2 ** (16 + 28 - fa)))
        w_acc = w * 2 ** (fa - 23) if fa >= 23 else round_half_up(Fraction(w, 2 ** (23 - fa)))
        expected = round_half_up(Fraction(term - w_acc, 2 ** GUARD_BITS))
        expected = max(-2 ** 31, min(INT32_MAX, expected))
        assert step([], [0], (x, w)) == (expected,)


def test_saturation_never_wraps_and_the_counter_is_sticky():
    program = tiny("x + w", fmt="angle", inputs=(("x", "angle"), ("w", "angle")), consts=())
    step = compile_step(program, "fixed")
    counters = [0]
    assert step([], counters, (INT32_MAX, 1)) == (INT32_MAX,) and counters == [1]
    assert step([], counters, (-2 ** 31, -5)) == (-2 ** 31,) and counters == [2]
    assert step([], counters, (5, 6)) == (11,) and counters == [2]         # counts stay
    assert program.counters() == ["t"]


def test_constants_that_do_not_fit_and_sums_that_could_leave_int64_are_refused():
    with pytest.raises(FormatError, match=r"^k: .*does not fit Q16"):
        check_int64(tiny("k*x", consts=(("k", "k_x1", 40000.0),)))
    # a full-range product (Q16·Q16 = Q32) brought up to a Q31 target's guard bits (Q39) needs
    # 2^62 · 2^7: the bound check refuses it before any integer code exists
    b = Builder("wide")
    b.input("p", "rate_sq")
    b.input("q", "rate_sq")
    b.let("t", "gamma", "p*q + p")
    b.output("t")
    with pytest.raises(FormatError, match=r"^t: the int64 sum can reach"):
        check_int64(b.build())
    compile_step(b.build(), "float")                  # the float model takes it


def test_the_lookup_tables_follow_sin_within_the_interpolation_bound():
    # through the integer model's own table code (the same the C does, checked bit-exact)
    b = Builder("sin")
    b.input("x", "angle")
    b.table("sin", "trig", math.sin, "sin(x)")
    b.let("s", "trig", "sin(x)")
    b.output("s")
    step = compile_step(b.build(), "fixed")
    worst = 0.0
    for i in range(4001):
        x = -8.0 + 16.0 * i / 4000 * 0.999
        (raw,) = step([], [], (round(x * 2 ** 28),))
        worst = max(worst, abs(raw / 2 ** 30 - math.sin(x)))
    assert worst < (2 * math.pi / 1024) ** 2 / 8 + 1e-8
    assert worst > 1e-7                               # the bound is near what is reached


def test_exact_constants_are_normalised_away_in_both_models():
    program = tiny("one*x + zero*w", fmt="angle", consts=(("one", "phi", 1.0), ("zero", "phi", 0.0)))
    assert program.body[0].text() == "x"
    assert "zero" not in python_source(program, "fixed") and "1.0" not in python_source(program, "float")
