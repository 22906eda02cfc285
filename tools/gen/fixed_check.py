"""The generated C step against the Python integer model, and its cross-compiled footprint.

* the host build and its loading with ctypes are ``firmware/arith/native.py``'s (the same code
  that runs ``--arith c`` in the firmware);
* golden vectors: :func:`nominal_vectors` records the inputs of an in-process fixed-point run of
  a scenario, :func:`random_vectors` draws saturation-heavy inputs over the whole int32 range;
* :func:`replay` runs both models on the same vectors and compares state, counters and outputs
  after every step;
* :func:`cross_compile` builds the C for Cortex-M4 (``arm-none-eabi-gcc``, where installed),
  reports its size and every undefined symbol (a soft 64-bit multiply or floating-point helper
  would show up there).
"""
from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

from exohil.firmware.arith.cortex_m4 import ICOUNT_SHIFT, INSTRUCTIONS_PER_TICK, LINKER_SCRIPT, M4_FLAGS, QEMU, QEMU_MACHINE
from exohil.firmware.arith.emit_python import compile_step
from exohil.firmware.arith.native import CFLAGS, CompilerError, CStep, first_error, write_source
from exohil.firmware.arith.program import INT32_MAX, INT32_MIN, Program

#: helpers that mean the C did not compile to inline integer instructions
SOFT_HELPER_PREFIXES = ("__aeabi_l", "__aeabi_f", "__aeabi_d", "__aeabi_i2", "__aeabi_ui2", "__mul", "__div",
                        "__ashl", "__ashr", "__lshr", "__float", "__fix", "__add", "__sub")


def nominal_vectors(scenario, name: str | None = None) -> tuple[Program, list[int], list[tuple]]:
    """(program, initial state, inputs of every step) of an in-process fixed-point run of
    ``scenario``'s controller (or ``name``)."""
    from exohil.tools.rig.closed_loop import make_controller, run_closed_loop
    controller = make_controller(scenario, name, arith="fixed")
    run = controller.run
    inputs, initial = [], []
    step = run.step

    def recording_step(state, counters, values):
        if not inputs:
            initial.extend(state)
        inputs.append(values)
        return step(state, counters, values)
    run.step = recording_step
    run_closed_loop(scenario, controller)
    return controller.program, initial, inputs


def random_vectors(program: Program, steps: int, seed: int) -> list[tuple]:
    """Inputs drawn from the whole int32 range a third of the time, else from ±1/8 of it:
    saturation-heavy, every signal is driven to its limits."""
    rng = random.Random(seed)
    n = len(program.inputs)
    return [tuple(rng.randint(INT32_MIN, INT32_MAX) if rng.random() < 0.3 else rng.randint(-2 ** 28, 2 ** 28)
                  for _ in range(n)) for _ in range(steps)]


def replay(program: Program, c_step: CStep, initial_state: list[int], inputs: list[tuple]) -> dict:
    """Both models from ``initial_state`` over ``inputs``: steps, the first step where state,
    counters or outputs differ (None if never), and the saturations counted."""
    py_step = compile_step(program, "fixed")
    names = program.counters()
    s_py, s_c = list(initial_state), list(initial_state)
    c_py, c_c = [0] * len(names), [0] * len(names)
    first = None
    for k, values in enumerate(inputs):
        out_py, out_c = py_step(s_py, c_py, values), c_step(s_c, c_c, values)
        if first is None and (out_py != out_c or s_py != s_c or c_py != c_c):
            first = {"step": k, "state": [n for (n, _, _), a, b in zip(program.state, s_py, s_c) if a != b],
                     "counters": [n for n, a, b in zip(names, c_py, c_c) if a != b],
                     "outputs": [n for n, a, b in zip(program.outputs, out_py, out_c) if a != b]}
    return {"steps": len(inputs), "first_mismatch": first, "saturations": sum(c_py),
            "saturated_signals": sum(1 for c in c_py if c), "signals_with_counter": len(names)}


def cross_compile(program: Program, workdir: Path, compiler: str = "arm-none-eabi-gcc",
                  flags: list[str] = M4_FLAGS) -> dict | None:
    """Object of the C step for ``flags`` (default Cortex-M4): section sizes (bytes) and
    undefined symbols; None when the cross compiler is not installed."""
    if shutil.which(compiler) is None:
        return None
    source = write_source(program, workdir)
    obj = workdir / f"{program.name}_step_m4.o"
    done = subprocess.run([compiler, *CFLAGS, *flags, "-c", str(source), "-o", str(obj)],
                          capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        raise CompilerError(f"{compiler} refused {source}: {first_error(done.stderr)}")
    prefix = compiler[:-len("gcc")]
    sizes = {}
    for line in subprocess.run([prefix + "size", "-A", str(obj)], capture_output=True, text=True,
                               timeout=60).stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            key = ".text" if parts[0].startswith(".text") else parts[0]
            sizes[key] = sizes.get(key, 0) + int(parts[1])
    undefined = [l.split()[-1] for l in subprocess.run([prefix + "nm", "-u", str(obj)], capture_output=True,
                                                       text=True, timeout=60).stdout.splitlines() if l.strip()]
    return {"compiler": compiler, "flags": list(flags), "text_bytes": sizes.get(".text", 0),
            "rodata_bytes": sizes.get(".rodata", 0), "undefined_symbols": undefined,
            "soft_helpers": [u for u in undefined if u.startswith(SOFT_HELPER_PREFIXES)]}


# -- running the Cortex-M4 build on an emulated Cortex-M4 ------------------------------------------
FNV_OFFSET, FNV_PRIME = 0xcbf29ce484222325, 0x100000001b3

HARNESS = """
/* Generated by tools/gen/fixed_check.py: golden vectors through exohil_step on a bare Cortex-M4;
   one FNV-1a hash of outputs, state and counters per step, printed by semihosting; then the
   SysTick ticks spent inside exohil_step over all steps (under QEMU -icount: instructions). */
#include <stdint.h>
#define SYST_CSR (*(volatile uint32_t *)0xE000E010)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018)
void exohil_step(int32_t *state, uint32_t *counters, const int32_t *in, int32_t *out);
static int semihost(int op, const void *arg)
{{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}}
static uint64_t mix(uint64_t h, const void *words, int n)
{{
    const uint32_t *w = words;
    for (int i = 0; i < n; ++i) {{ h ^= w[i]; h *= {prime}ull; }}
    return h;
}}
static const int32_t INITIAL[{ns}] = {{{initial}}};
static const int32_t INPUTS[{steps}][{ni}] = {{{inputs}}};
void reset(void);
__attribute__((section(".vectors"), used)) static const void *vectors[2] = {{(void *)0x00400000, (void *)reset}};
void reset(void)
{{
    int32_t state[{ns}], out[{no}];
    uint32_t counters[{nc}];
    char line[18];
    for (int i = 0; i < {ns}; ++i) state[i] = INITIAL[i];
    for (int i = 0; i < {nc}; ++i) counters[i] = 0;
    uint64_t ticks = 0;
    SYST_RVR = 0xFFFFFF;
    SYST_CVR = 0;
    SYST_CSR = 5;                           /* enabled, processor clock, no interrupt */
    for (int k = 0; k < {steps}; ++k) {{
        uint32_t before = SYST_CVR;
        exohil_step(state, counters, INPUTS[k], out);
        ticks += (before - SYST_CVR) & 0xFFFFFF;           /* counts down, wraps at 2^24 */
        uint64_t h = mix(mix(mix({offset}ull, out, {no}), state, {ns}), counters, {nc});
        for (int i = 15; i >= 0; --i) {{ line[i] = "0123456789abcdef"[h & 15]; h >>= 4; }}
        line[16] = '\\n';
        line[17] = 0;
        semihost(0x04, line);
    }}
    char tline[24] = "ticks ";
    for (int i = 15; i >= 0; --i) {{ tline[6 + i] = "0123456789abcdef"[ticks & 15]; ticks >>= 4; }}
    tline[22] = '\\n';
    tline[23] = 0;
    semihost(0x04, tline);
    semihost(0x18, (const void *)0x20026);
    for (;;) {{}}
}}
"""


def step_hashes(program: Program, initial_state: list[int], inputs: list[tuple]) -> list[int]:
    """What the harness prints: per step, FNV-1a over the outputs, state and counters (as uint32)."""
    step = compile_step(program, "fixed")
    state, counters, out = list(initial_state), [0] * len(program.counters()), []
    for values in inputs:
        h = FNV_OFFSET
        for w in (*step(state, counters, values), *state, *counters):
            h = ((h ^ (w & 0xFFFFFFFF)) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
        out.append(h)
    return out


def run_on_cortex_m4(program: Program, initial_state: list[int], inputs: list[tuple], workdir: Path,
                     compiler: str = "arm-none-eabi-gcc") -> dict | None:
    """Build the C step and the golden vectors for Cortex-M4, run them on QEMU's ``mps2-an386``
    and compare every step's hash with the Python integer model; None when the cross compiler
    or QEMU is not installed."""
    if shutil.which(compiler) is None or shutil.which(QEMU) is None:
        return None
    source = write_source(program, workdir)
    (workdir / "harness.c").write_text(HARNESS.format(
        prime=FNV_PRIME, offset=FNV_OFFSET, ns=len(program.state), ni=len(program.inputs),
        no=len(program.outputs), nc=len(program.counters()), steps=len(inputs),
        initial=", ".join(map(str, initial_state)),
        inputs=", ".join("{" + ", ".join(map(str, v)) + "}" for v in inputs)))
    (workdir / "m4.ld").write_text(LINKER_SCRIPT)
    elf = workdir / "golden_m4.elf"
    done = subprocess.run([compiler, *CFLAGS, *M4_FLAGS, "-ffreestanding", "-nostdlib", "-nostartfiles",
                           "-T", str(workdir / "m4.ld"), "-Wl,-e,reset", str(workdir / "harness.c"),
                           str(source), "-o", str(elf)], capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        raise CompilerError(f"{compiler} refused the Cortex-M4 harness: {first_error(done.stderr)}")
    run = subprocess.run([QEMU, "-M", QEMU_MACHINE, "-nographic", "-monitor", "none", "-serial", "none",
                          "-icount", f"shift={ICOUNT_SHIFT}",
                          "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)],
                         capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    # semihosting SYS_WRITE0 output goes to QEMU's stderr
    text = run.stdout + run.stderr
    got = [int(word, 16) for word in text.split()
           if len(word) == 16 and all(c in "0123456789abcdef" for c in word)]
    ticks = [int(line.split()[1], 16) for line in text.splitlines() if line.startswith("ticks ")]
    if ticks:
        got = got[:-1] if got and got[-1] == ticks[0] else got        # the ticks word is not a hash
    expected = step_hashes(program, initial_state, inputs)
    first = next((k for k, (a, b) in enumerate(zip(got, expected)) if a != b), None)
    if first is None and len(got) != len(expected):
        first = min(len(got), len(expected))
    per_step = ticks[0] * INSTRUCTIONS_PER_TICK / len(expected) if ticks and expected else None
    return {"machine": f"{QEMU} -M {QEMU_MACHINE} (Cortex-M4)", "steps": len(expected), "steps_run": len(got),
            "first_mismatch_step": first, "hashes": got, "instructions_per_step": per_step}
