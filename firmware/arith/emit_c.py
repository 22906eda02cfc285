"""The program as C: ``exohil_step(state, counters, in, out)`` on int32 words, with the same
integer semantics as the Python integer model (``emit_python.py``), statement for statement.

Assumptions of the C (checked by the host test; true of gcc and arm-none-eabi-gcc): ``>>`` on
a negative ``int64_t`` is an arithmetic shift; conversion of ``int64_t`` to ``uint32_t`` is
modulo 2^32 (the standard's rule). Left shifts of signed values are written as multiplications
by a power of two (no undefined behaviour); every other operation is exact by the int64 bound
``program.check_int64`` proved.
"""
from __future__ import annotations

import hashlib

from exohil.firmware.arith.program import (Assign, Program, accumulator_frac, check_int64, needs_saturation, signed_sum,
                                    term_frac, walk)
from exohil.firmware.arith.tables import (ENTRIES, FRACTION_SHIFT, INDEX_BITS, PHASE_GAIN, PHASE_SHIFT,
                                   table_values)

PRELUDE = f"""#include <stdint.h>

static inline int64_t rnd(int64_t x, int s) {{ return (x + ((int64_t)1 << (s - 1))) >> s; }}

static inline int32_t sat32(int64_t x, uint32_t *count)
{{
    if (x > INT32_MAX) {{ if (*count != UINT32_MAX) ++*count; return INT32_MAX; }}
    if (x < INT32_MIN) {{ if (*count != UINT32_MAX) ++*count; return INT32_MIN; }}
    return (int32_t)x;
}}

/* direction-preserving saturation: |limited|/|wanted| in Q30, in [0, 1], rounded down so that the
   factor times wanted never exceeds the limit; a restoring division of 30 quotient bits in 32-bit
   words (a 64-bit divide would be a soft helper on Cortex-M4) */
static inline int32_t shrink(int32_t limited, int32_t wanted)
{{
    uint32_t l = limited < 0 ? 0u - (uint32_t)limited : (uint32_t)limited;
    uint32_t w = wanted < 0 ? 0u - (uint32_t)wanted : (uint32_t)wanted;
    if (limited == wanted || l >= w) return (int32_t)1 << 30;
    uint32_t q = 0, r = l;                 /* r < w <= 2^31: r << 1 fits */
    for (int i = 0; i < 30; ++i) {{
        r <<= 1;
        q <<= 1;
        if (r >= w) {{ r -= w; q |= 1u; }}
    }}
    return (int32_t)q;
}}

/* periodic table: angle Q28 -> phase of one turn in 32 bits (wraps by design), linear interpolation */
static inline int32_t lut(const int32_t *t, int32_t x)
{{
    uint32_t ph = (uint32_t)(((int64_t)x * {PHASE_GAIN}) >> {PHASE_SHIFT});
    uint32_t i = ph >> {32 - INDEX_BITS};
    int32_t t0 = t[i];
    int64_t d = (int64_t)(t[i + 1] - t0) * (int64_t)((ph >> {FRACTION_SHIFT}) & 0xFFFFu);
    return t0 + (int32_t)((d + 32768) >> 16);
}}
"""


class _Emitter:
    def __init__(self, program: Program):
        self.p = program
        self.fmts = program.formats()
        self.counter = {name: i for i, name in enumerate(program.counters())}
        self.lines: list[str] = []

    def name(self, n: str) -> str:
        return f"K_{n}" if n in self.p.constants else n

    def term(self, t, fa: int) -> str:
        f = [self.name(x) for x in t.factors]
        expr = f"(int64_t){f[0]} * {f[1]}" if len(f) == 2 else f"(int64_t){f[0]}"
        shift = term_frac(t, self.fmts) - fa
        if shift > 0:
            expr = f"rnd({expr}, {shift})"
        elif shift < 0:
            expr = f"({expr} * ((int64_t)1 << {-shift}))"
        return expr

    def assign(self, s: Assign, pad: str) -> None:
        if s.call is not None:
            fname, args = s.call
            a = [self.name(n) for n in args]
            if fname == "clamp":
                self.lines.append(f"{pad}{s.target} = {a[0]} < {a[1]} ? {a[1]} : ({a[0]} > {a[2]} ? {a[2]} : {a[0]});")
            elif fname == "shrink":
                assert s.fmt.frac == 30, "the C shrink() returns Q30"
                self.lines.append(f"{pad}{s.target} = shrink({a[0]}, {a[1]});")
            else:
                self.lines.append(f"{pad}{s.target} = lut(T_{fname}, {a[0]});")
            return
        fa = accumulator_frac(s, self.fmts)
        expr = signed_sum(s.terms, lambda t: self.term(t, fa))
        if fa > s.fmt.frac:
            expr = f"rnd({expr}, {fa - s.fmt.frac})"
        if needs_saturation(s, self.fmts):
            expr = f"sat32({expr}, &counters[{self.counter[s.target]}])"
        else:
            expr = f"(int32_t)({expr})"
        note = f"{s.target} = {s.text()}, Q{s.fmt.frac}" + (f"; {s.eq}" if s.eq else "")
        self.lines.append(f"{pad}/* {note} */")
        self.lines.append(f"{pad}{s.target} = {expr};")

    def block(self, body, pad: str) -> None:
        for s in body:
            if isinstance(s, Assign):
                self.assign(s, pad)
            else:
                cond = " || ".join(f"{a} != {b}" for a, b in s.pairs)
                self.lines.append(f"{pad}if ({cond}) {{")
                self.block(s.body, pad + "    ")
                self.lines.append(f"{pad}}}")

    def source(self) -> str:
        p = self.p
        temps = []
        for s in walk(p.body):
            if isinstance(s, Assign) and s.target not in temps:
                temps.append(s.target)
        out = [f"/* Generated by exohil (firmware/arith/emit_c.py) from the program '{p.name}': do not edit. */",
               f"/* program hash {program_hash(p)} */", PRELUDE,
               f"#define EXOHIL_STATE_LEN {len(p.state)}", f"#define EXOHIL_INPUT_LEN {len(p.inputs)}",
               f"#define EXOHIL_OUTPUT_LEN {len(p.outputs)}", f"#define EXOHIL_COUNTER_LEN {len(self.counter)}",
               ""]
        used = p.used_names()
        for n, (fmt, value) in p.constants.items():
            if n in used:
                out.append(f"static const int32_t K_{n} = {p.raw_constant(n)};  /* {value:.9g} in Q{fmt.frac} */")
        called = {s.call[0] for s in walk(p.body) if isinstance(s, Assign) and s.call}
        for n, table in p.tables.items():
            if n not in called:
                continue
            vals = table_values(table.func, table.fmt.frac)
            out.append(f"/* {table.why}, Q{table.fmt.frac}, {ENTRIES} entries per turn + 1 */")
            out.append(f"static const int32_t T_{n}[{len(vals)}] = {{")
            for i in range(0, len(vals), 8):
                out.append("    " + ", ".join(str(v) for v in vals[i:i + 8]) + ",")
            out.append("};")
        out += ["", "const char exohil_counter_names[] = \"" + ",".join(self.counter) + "\";", "",
                "/* the interface, for a caller that links this step without exohil's headers: the lengths of",
                "   state, in, out and counters; each word's name and its fraction bits (value = word / 2^frac) */",
                f"const int32_t exohil_lengths[4] = {{{len(p.state)}, {len(p.inputs)}, {len(p.outputs)}, "
                f"{len(self.counter)}}};",
                *_names_and_fracs("state", [(n, f) for n, f, _ in p.state]),
                *_names_and_fracs("input", list(p.inputs)),
                *_names_and_fracs("output", [(n, self.fmts[n]) for n in p.outputs]), "",
                "void exohil_step(int32_t *state, uint32_t *counters, const int32_t *in, int32_t *out)", "{"]
        out += [f"    const int32_t {n} = in[{i}];" for i, (n, _) in enumerate(p.inputs) if n in used]
        out += [f"    const int32_t {n} = state[{i}];" for i, (n, _, _) in enumerate(p.state) if n in used]
        if temps:
            out.append(f"    int32_t {', '.join(temps)};")
        self.lines = []
        self.block(p.body, "    ")
        out += self.lines
        out += [f"    state[{i}] = {nxt};" for i, (n, _, nxt) in enumerate(p.state) if nxt != n]
        out += [f"    out[{i}] = {n};" for i, n in enumerate(p.outputs)]
        out += ["}", ""]
        return "\n".join(out)


def _names_and_fracs(kind: str, named_formats: list) -> list[str]:
    names = ",".join(n for n, _ in named_formats)
    fracs = ", ".join(str(f.frac) for _, f in named_formats)
    return [f"const char exohil_{kind}_names[] = \"{names}\";",
            f"const int8_t exohil_{kind}_frac[{max(1, len(named_formats))}] = {{{fracs or '0'}}};"]


def program_hash(program: Program) -> str:
    """Hash of everything the generated code depends on (statements, formats, raw constants)."""
    from exohil.firmware.arith.emit_python import python_source
    return hashlib.sha256(python_source(program, "fixed").encode()).hexdigest()[:16]


def c_source(program: Program) -> str:
    check_int64(program)
    return _Emitter(program).source()
