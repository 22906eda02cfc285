"""A controller step as a list of statements: the one description that the float model, the
bit-accurate integer model and the C source are generated from.

Each statement assigns a signed sum of terms to a target that declares its Q format
(``firmware/qformats.py``)::

    b.let("hip_e1", "angle", "hip_z1 + hip_l1*hip_innov", "eq. (11)")

A term is a name or the product of two names (signals, inputs, state or constants). Products of
three names, divisions, literals and any other syntax are refused: every narrowing point of the
fixed-point code is a statement with a declared format, so the integer model and the C code
narrow at exactly the same places. Besides sums there are primitive calls, ``clamp(x, lo, hi)``,
``shrink(limited, wanted)`` (the factor |limited|/|wanted| in [0, 1] of a saturation that kept
the sign, exactly 1 when |limited| >= |wanted|; rounded down in integers, so that factor·wanted
never exceeds the limit) and the lookup tables (``sin(x)``, ``cos(x)``, ``inv_det(x)``: periodic functions of an angle),
and ``when(cond)`` blocks whose condition is ``a != b or c != d``.

Integer semantics (the accumulation rule, ``qformats.GUARD_BITS``): products are exact in int64;
a single term is rounded (half up) straight to the target's format; in a sum where any term has
more fraction bits than the target, every term is brought to the target's format plus the guard
bits (rounded half up by an arithmetic right shift, or shifted left
exactly), the terms are summed in int64, the sum is rounded half up to the target and saturated
to int32, and the target's sticky saturation counter counts every saturation. Otherwise the
terms are shifted left exactly to the target's format and summed. :func:`check_int64` bounds
every sum with every operand at the edge of its format against 2^63 (before any integer code is
generated; the float model takes any constant).

Normalisation at build time, exact in both arithmetics: terms with a constant factor of
exactly 0 are dropped, a constant factor of exactly 1 is dropped from its product.
"""
from __future__ import annotations

import ast
import keyword
import math
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable

from exohil.firmware.qformats import GUARD_BITS, FormatError, QFormat, lookup

INT32_MIN, INT32_MAX = -(2 ** 31), 2 ** 31 - 1
INT64_MAX = 2 ** 63 - 1


class ProgramError(ValueError):
    """A statement the description language does not accept (one line)."""


@dataclass(frozen=True)
class Term:
    sign: int                        # +1 or −1
    factors: tuple[str, ...]         # one name, or two for a product


@dataclass(frozen=True)
class Assign:
    target: str
    fmt: QFormat
    terms: tuple[Term, ...] = ()
    call: tuple[str, tuple[str, ...]] | None = None      # (primitive, argument names)
    source: str = ""
    eq: str = ""

    def text(self) -> str:
        """The statement's right-hand side after normalisation."""
        if self.call is not None:
            return f"{self.call[0]}({', '.join(self.call[1])})"
        return signed_sum(self.terms, lambda t: "*".join(t.factors))


def signed_sum(terms, render) -> str:
    """``render(term)`` of each term joined with the terms' signs: 'a - b + c'."""
    out = ""
    for i, t in enumerate(terms):
        op = ("-" if t.sign < 0 else "") if i == 0 else (" - " if t.sign < 0 else " + ")
        out += op + render(t)
    return out


@dataclass(frozen=True)
class When:
    pairs: tuple[tuple[str, str], ...]      # true if any a != b
    body: tuple
    source: str = ""


@dataclass(frozen=True)
class Table:
    """A 2π-periodic function of an angle, tabulated over one turn for the integer model."""
    name: str
    fmt: QFormat
    func: Callable[[float], float]
    why: str


@dataclass
class Program:
    name: str
    inputs: list[tuple[str, QFormat]] = field(default_factory=list)
    state: list[tuple[str, QFormat, str]] = field(default_factory=list)    # (name, format, next value)
    constants: dict[str, tuple[QFormat, float]] = field(default_factory=dict)
    tables: dict[str, Table] = field(default_factory=dict)
    body: list = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)
    roles: dict[str, str] = field(default_factory=dict)      # what an output means -> its name

    def formats(self) -> dict[str, QFormat]:
        """Format of every name: inputs, state, constants and statement targets."""
        out = {n: f for n, f in self.inputs}
        out.update({n: f for n, f, _ in self.state})
        out.update({n: f for n, (f, _) in self.constants.items()})
        for s in walk(self.body):
            if isinstance(s, Assign):
                out[s.target] = s.fmt
        return out

    def raw_constant(self, name: str) -> int:
        fmt, value = self.constants[name]
        try:
            return fmt.to_int(value)
        except FormatError as err:
            raise FormatError(f"{name}: {err}") from None

    def used_names(self) -> set[str]:
        """Every name a statement, a condition, a next state value or an output reads."""
        used = set(self.outputs) | {nxt for _, _, nxt in self.state}
        for s in walk(self.body):
            if isinstance(s, Assign):
                used.update(f for t in s.terms for f in t.factors)
                if s.call:
                    used.update(s.call[1])
            else:
                used.update(x for pair in s.pairs for x in pair)
        return used

    def counters(self) -> list[str]:
        """Targets with a saturation counter, in counter order."""
        fmts = self.formats()
        return [s.target for s in walk(self.body) if isinstance(s, Assign) and needs_saturation(s, fmts)]


def walk(body):
    for s in body:
        yield s
        if isinstance(s, When):
            yield from walk(s.body)


PRIMITIVES = {"clamp": 3, "shrink": 2}

#: names the generated code uses itself (Python and C), and C's keywords: refused as signal names
RESERVED = frozenset({"S", "C", "I", "step", "state", "counters", "in", "out", "rnd", "sat32", "lut", "shrink",
                      "auto", "break", "case", "char", "const", "continue", "default", "do", "double",
                      "else", "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long",
                      "register", "restrict", "return", "short", "signed", "sizeof", "static", "struct",
                      "switch", "typedef", "union", "unsigned", "void", "volatile", "while"})


class Builder:
    """Collects a :class:`Program`; every statement is parsed and checked as it is added."""

    def __init__(self, name: str):
        self.program = Program(name)
        self._known: dict[str, QFormat] = {}
        self._state_names: set[str] = set()
        self._blocks = [self.program.body]

    # declarations -------------------------------------------------------------------------
    def input(self, name: str, fmt: str) -> str:
        self._declare(name, lookup(fmt))
        self.program.inputs.append((name, lookup(fmt)))
        return name

    def state(self, name: str, fmt: str) -> str:
        self._declare(name, lookup(fmt))
        self._state_names.add(name)
        self.program.state.append((name, lookup(fmt), name))
        return name

    def const(self, name: str, fmt: str, value: float) -> str:
        self._declare(name, lookup(fmt))
        self.program.constants[name] = (lookup(fmt), float(value))
        return name

    def table(self, name: str, fmt: str, func, why: str) -> None:
        self.program.tables[name] = Table(name, lookup(fmt), func, why)

    def output(self, *names: str, **roles: str) -> None:
        """Outputs of the step, in order; ``roles`` name some of them (role=name) for the caller."""
        for n in (*names, *roles.values()):
            self._need(n, "output")
            if n not in self.program.outputs:
                self.program.outputs.append(n)
        self.program.roles.update(roles)

    def next_state(self, name: str, value: str) -> None:
        """The state ``name`` takes the value of ``value`` for the next step (same format)."""
        self._need(value, f"next value of {name}")
        for i, (n, f, _) in enumerate(self.program.state):
            if n == name:
                if self._known[value].frac != f.frac:
                    raise ProgramError(f"next value of {name}: {value} is Q{self._known[value].frac}, "
                                       f"the state is Q{f.frac}")
                self.program.state[i] = (n, f, value)
                return
        raise ProgramError(f"next_state: {name!r} is not a state variable")

    # statements ---------------------------------------------------------------------------
    def let(self, target: str, fmt: str, expr: str, eq: str = "") -> str:
        """``target = expr`` in format ``fmt``; returns ``target``."""
        q = lookup(fmt)
        if target in self._state_names:
            raise ProgramError(f"{target} = {expr}: a state variable is not assigned; give its next value")
        if target in self.program.constants or any(target == n for n, _ in self.program.inputs):
            raise ProgramError(f"{target} = {expr}: cannot assign to an input or a constant")
        if target in self._known and self._known[target].frac != q.frac:
            raise ProgramError(f"{target}: declared Q{self._known[target].frac}, assigned Q{q.frac}")
        _check_name(target)
        try:
            tree = ast.parse(expr, mode="eval").body
        except SyntaxError:
            raise ProgramError(f"{target} = {expr}: not an expression") from None
        if isinstance(tree, ast.Call):
            stmt = self._call(target, q, tree, expr, eq)
        else:
            terms = self._normalise(tuple(self._terms(tree, 1, target, expr)))
            if not terms:
                raise ProgramError(f"{target} = {expr}: every term is zero")
            stmt = Assign(target, q, terms, None, expr, eq)
        self._known[target] = q
        self._blocks[-1].append(stmt)
        return target

    @contextmanager
    def when(self, cond: str):
        """Statements that run only if ``cond`` (``a != b or c != d``) holds. A name first
        assigned inside the block is not defined after it (it may not have run)."""
        pairs = self._condition(cond)
        body: list = []
        before = set(self._known)
        self._blocks.append(body)
        try:
            yield
        finally:
            self._blocks.pop()
            for name in set(self._known) - before:
                del self._known[name]
        self._blocks[-1].append(When(pairs, tuple(body), cond))

    def build(self) -> Program:
        if not self.program.outputs:
            raise ProgramError(f"program {self.program.name}: no outputs")
        return self.program

    # parsing ------------------------------------------------------------------------------
    def _declare(self, name: str, fmt: QFormat) -> None:
        _check_name(name)
        if name in self._known:
            raise ProgramError(f"{name}: declared twice")
        self._known[name] = fmt

    def _need(self, name: str, where: str) -> None:
        if name not in self._known:
            raise ProgramError(f"{where}: {name!r} is not defined before use")

    def _terms(self, node, sign, target, expr):
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub)):
            yield from self._terms(node.left, sign, target, expr)
            yield from self._terms(node.right, sign if isinstance(node.op, ast.Add) else -sign, target, expr)
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            yield from self._terms(node.operand, -sign, target, expr)
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
            left, right = node.left, node.right
            while isinstance(left, ast.UnaryOp) and isinstance(left.op, ast.USub):     # -a*b = (-a)*b
                left, sign = left.operand, -sign
            node = ast.BinOp(left, node.op, right)
            if not (isinstance(node.left, ast.Name) and isinstance(node.right, ast.Name)):
                raise ProgramError(f"{target} = {expr}: a product must be of two names "
                                   f"(give the inner product its own statement and format)")
            yield Term(sign, (self._name(node.left, target, expr), self._name(node.right, target, expr)))
        elif isinstance(node, ast.Name):
            yield Term(sign, (self._name(node, target, expr),))
        else:
            raise ProgramError(f"{target} = {expr}: {ast.unparse(node)!r} is not a name, a product of two "
                               f"names or a sum of them")

    def _name(self, node: ast.Name, target, expr) -> str:
        self._need(node.id, f"{target} = {expr}")
        return node.id

    def _normalise(self, terms):
        out = []
        for t in terms:
            consts = [f for f in t.factors if f in self.program.constants]
            if any(self.program.constants[f][1] == 0.0 for f in consts):
                continue
            if len(t.factors) == 2:
                ones = [f for f in t.factors if f in self.program.constants and self.program.constants[f][1] == 1.0]
                if ones:
                    rest = list(t.factors)
                    rest.remove(ones[0])
                    t = Term(t.sign, tuple(rest))
            out.append(t)
        return tuple(out)

    def _call(self, target, q, node: ast.Call, expr, eq) -> Assign:
        fname = node.func.id if isinstance(node.func, ast.Name) else "?"
        args = node.args
        if node.keywords or not all(isinstance(a, ast.Name) for a in args):
            raise ProgramError(f"{target} = {expr}: call arguments must be names")
        names = tuple(self._name(a, target, expr) for a in args)
        if fname in self.program.tables:
            table = self.program.tables[fname]
            if len(names) != 1 or self._known[names[0]].name != "angle":
                raise ProgramError(f"{target} = {expr}: a table takes one angle")
            if table.fmt.frac != q.frac:
                raise ProgramError(f"{target} = {expr}: table {fname} is Q{table.fmt.frac}, target Q{q.frac}")
        elif fname in PRIMITIVES:
            if len(names) != PRIMITIVES[fname]:
                raise ProgramError(f"{target} = {expr}: {fname} takes {PRIMITIVES[fname]} arguments")
            if fname == "clamp" and any(self._known[n].frac != q.frac for n in names):
                raise ProgramError(f"{target} = {expr}: clamp needs its arguments in the target's format")
            if fname == "shrink" and (q.name != "scale" or self._known[names[0]].frac != self._known[names[1]].frac):
                raise ProgramError(f"{target} = {expr}: shrink takes two names of one format into a 'scale' target")
        else:
            raise ProgramError(f"{target} = {expr}: unknown function {fname!r} (expected "
                               f"{', '.join([*PRIMITIVES, *self.program.tables])})")
        return Assign(target, q, (), (fname, names), expr, eq)

    def _condition(self, cond: str):
        tree = ast.parse(cond, mode="eval").body
        parts = tree.values if isinstance(tree, ast.BoolOp) and isinstance(tree.op, ast.Or) else [tree]
        pairs = []
        for p in parts:
            if not (isinstance(p, ast.Compare) and len(p.ops) == 1 and isinstance(p.ops[0], ast.NotEq)
                    and isinstance(p.left, ast.Name) and isinstance(p.comparators[0], ast.Name)):
                raise ProgramError(f"when {cond}: expected 'a != b or c != d'")
            pairs.append((self._name(p.left, "when", cond), self._name(p.comparators[0], "when", cond)))
        return tuple(pairs)


def _check_name(name: str) -> None:
    if (not name.isidentifier() or name.startswith("_") or keyword.iskeyword(name) or name in RESERVED
            or name.startswith(("K_", "T_"))):
        raise ProgramError(f"{name!r}: expected an identifier that is not a Python or C keyword, not one of the "
                           f"generated code's own names and not starting with '_', 'K_' or 'T_'")


# integer semantics, shared by the Python and C emitters ---------------------------------------
def term_frac(term: Term, fmts: dict[str, QFormat]) -> int:
    return sum(fmts[f].frac for f in term.factors)


def accumulator_frac(stmt: Assign, fmts: dict[str, QFormat]) -> int:
    """Fraction bits of the statement's int64 sum (the accumulation rule): a single term is
    rounded straight to the target; a sum with a term finer than the target gets guard bits."""
    if len(stmt.terms) > 1 and any(term_frac(t, fmts) > stmt.fmt.frac for t in stmt.terms):
        return stmt.fmt.frac + GUARD_BITS
    return stmt.fmt.frac


def needs_saturation(stmt: Assign, fmts: dict[str, QFormat]) -> bool:
    """False only where the result provably fits: a call, or a plain copy of a same-format name
    (``fmts``: :meth:`Program.formats`)."""
    if stmt.call is not None:
        return False
    return not (len(stmt.terms) == 1 and stmt.terms[0].sign > 0 and len(stmt.terms[0].factors) == 1
                and term_frac(stmt.terms[0], fmts) == stmt.fmt.frac)


def _magnitude(name: str, program: Program) -> int:
    if name in program.constants:
        return abs(program.raw_constant(name))
    return 2 ** 31


def _worst_sum(stmt: Assign, program: Program, fmts: dict[str, QFormat]) -> int:
    """The statement's largest possible int64 sum: every operand at the edge of its format,
    every constant at its quantised value."""
    fa = accumulator_frac(stmt, fmts)
    total = 0
    for t in stmt.terms:
        mag = math.prod(_magnitude(f, program) for f in t.factors)
        shift = term_frac(t, fmts) - fa
        total += (mag >> shift) + 1 if shift > 0 else mag << -shift
    return total


def worst_sums(program: Program) -> dict[str, int]:
    """The worst-case int64 sum of each statement, by target."""
    fmts = program.formats()
    return {s.target: _worst_sum(s, program, fmts) for s in walk(program.body)
            if isinstance(s, Assign) and s.call is None}


def check_int64(program: Program) -> None:
    """Refuse a program with a constant that does not fit its format, or whose worst-case sum
    (plus the rounding offset) could leave int64."""
    for name in program.constants:
        program.raw_constant(name)
    for target, total in worst_sums(program).items():
        if total + (1 << GUARD_BITS) > INT64_MAX:
            raise FormatError(f"{target}: the int64 sum can reach {total:.3e} > 2^63 "
                              f"(reduce the constants or the operand formats)")
