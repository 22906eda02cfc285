"""``exohil fixed-check``: generate the fixed-point C step, compile it, check it bit-exact against
the Python integer model on golden vectors, and report its Cortex-M4 footprint."""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

from exohil.firmware.registry import FIXED_POINT
from exohil.tools.rig.errors import RunError, UserError
from exohil.firmware.arith.native import CompilerError, build_host_step
from exohil.firmware.arith.cortex_m4 import M4_CLOCK_HZ, M4_CPI_RANGE, m4_step_time_us
from exohil.tools.gen.fixed_check import cross_compile, nominal_vectors, random_vectors, replay, run_on_cortex_m4
from exohil.tools.cli.options import add_json_option, add_scenario_option, write_json
from exohil.scenario.loader import load_scenario


#: random steps also run on the emulated Cortex-M4 (they are compiled into its image)
M4_RANDOM_STEPS = 5000


def add_subparser(sub) -> None:
    p = sub.add_parser("fixed-check", help="generated C step vs the Python integer model, bit for bit; "
                                           "Cortex-M4 size")
    add_scenario_option(p)
    p.add_argument("--controller", metavar="NAME", help="observer + MPC controller (default: the scenario's)")
    p.add_argument("--random-steps", type=int, default=20000, metavar="N",
                   help="steps of the saturation-heavy random run (default 20000)")
    p.add_argument("--seed", type=int, default=1, help="seed of the random run (default 1)")
    p.add_argument("--out", metavar="DIR", help="keep the C source, the objects and golden_vectors.json here")
    add_json_option(p, "the report")
    p.set_defaults(run=run)


def _verdict(r: dict) -> str:
    if r["first_mismatch"] is None:
        return "bit-exact (state, counters and outputs after every step)"
    m = r["first_mismatch"]
    return f"DIFFERS from step {m['step']}: state {m['state']}, counters {m['counters']}, outputs {m['outputs']}"


def run(args) -> int:
    scenario = load_scenario(args.scenario)
    name = args.controller or scenario.controller.name
    if name not in FIXED_POINT:
        raise UserError(f"--controller {name}: expected a controller with a fixed-point form, one of "
                        f"{', '.join(FIXED_POINT)}")
    if not 1 <= args.random_steps <= 10_000_000:
        raise UserError(f"--random-steps: expected an integer in [1, 10000000], got {args.random_steps}")
    if args.out:
        try:
            Path(args.out).mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise UserError(f"--out {args.out}: cannot create: {err.strerror}") from None
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.out) if args.out else Path(tmp)
        program, initial, nominal = nominal_vectors(scenario, name)
        randoms = random_vectors(program, args.random_steps, args.seed)
        zero = [0] * len(program.state)
        try:
            c_step = build_host_step(program, work)
            arm = cross_compile(program, work)
            on_m4 = {"nominal": run_on_cortex_m4(program, initial, nominal, work / "m4_nominal"),
                     "random": run_on_cortex_m4(program, zero, randoms[:M4_RANDOM_STEPS], work / "m4_random")}
        except CompilerError as err:
            raise UserError(str(err)) from None
        for run in on_m4.values():
            if run:
                run.pop("hashes")
        report = {"controller": name,
                  "nominal": replay(program, c_step, initial, nominal),
                  "random": {**replay(program, c_step, zero, randoms), "seed": args.seed},
                  "cortex_m4": arm, "cortex_m4_run": on_m4 if on_m4["nominal"] else None,
                  "counters": [*program.counters(), "inputs"]}
        if args.out:
            (work / "golden_vectors.json").write_text(json.dumps({
                "controller": name, "inputs": [n for n, _ in program.inputs],
                "state": [n for n, _, _ in program.state], "outputs": program.outputs,
                "initial_state": initial, "nominal_inputs": nominal}) + "\n")
    n, r = report["nominal"], report["random"]
    print(f"{name}: C step generated from firmware/step_program.py, compiled with gcc -O2 -Werror, "
          f"{n['signals_with_counter']} signals with saturation counters")
    print(f"  nominal run ({n['steps']} steps): {_verdict(n)}; {n['saturations']} saturations")
    print(f"  random run ({r['steps']} steps, seed {args.seed}): {_verdict(r)}; {r['saturations']} saturations "
          f"on {r['saturated_signals']} of {r['signals_with_counter']} signals")
    if arm is None:
        print("  Cortex-M4: arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi); skipped")
    else:
        helpers = ", ".join(arm["soft_helpers"]) or "none"
        print(f"  Cortex-M4 ({' '.join(arm['flags'])}): code {arm['text_bytes']} B, tables {arm['rodata_bytes']} B, "
              f"undefined symbols: {', '.join(arm['undefined_symbols']) or 'none'}; soft 64-bit/float helpers: {helpers}")
    runs = report["cortex_m4_run"]
    if runs is None:
        print("  Cortex-M4 run: needs arm-none-eabi-gcc and qemu-system-arm (bash scripts/setup.sh --cross); skipped")
    else:
        for label, run in runs.items():
            verdict = "bit-exact" if run["first_mismatch_step"] is None else f"DIFFERS from step {run['first_mismatch_step']}"
            print(f"  on {run['machine']}, {label} ({run['steps_run']} of {run['steps']} steps): {verdict}")
            if run.get("instructions_per_step"):
                lo, hi = m4_step_time_us(run["instructions_per_step"])
                period_us = 1e6 * scenario.run.ts_s
                run["estimated_us_per_step"] = [lo, hi]
                print(f"    {run['instructions_per_step']:.0f} instructions per step (emulated, -icount); at "
                      f"{M4_CLOCK_HZ / 1e6:g} MHz and {M4_CPI_RANGE[0]:g}–{M4_CPI_RANGE[1]:g} cycles per instruction "
                      f"{lo:.1f}–{hi:.1f} µs, {100 * lo / period_us:.2f}–{100 * hi / period_us:.2f} % of the "
                      f"{1000 * scenario.run.ts_s:g} ms period (an estimate, not a board measurement)")
    print("  DIAG_Arith counter indices: " + ", ".join(f"{i} {n}" for i, n in enumerate(report["counters"])))
    if args.json:
        write_json(args.json, report)
    if n["first_mismatch"] or r["first_mismatch"] or (runs and any(
            x["first_mismatch_step"] is not None for x in runs.values())):
        raise RunError("the C step and the Python integer model differ")
    if arm and arm["soft_helpers"]:
        raise RunError(f"the Cortex-M4 build calls soft helpers: {', '.join(arm['soft_helpers'])}")
    return 0
