"""``exohil gains``: compute an observer + MPC controller's gains offline, check them, write them."""
from __future__ import annotations

import math
import sys
from pathlib import Path

from exohil.design.fixed_gains import c_header, check
from exohil.firmware.arith.emit_c import c_source
from exohil.firmware.arith.program import worst_sums
from exohil.firmware.qformats import FormatError
from exohil.firmware.step_program import controller_program

from exohil.design.gains_builder import compute_gains
from exohil.design.stability import worst_rho
from exohil.tools.studies.beta_ranges import beta_ranges
from exohil.firmware.registry import CONTROLLERS
from exohil.tools.rig.errors import UserError
from exohil.tools.cli.options import add_scenario_option
from exohil.scenario.loader import load_scenario


def add_subparser(sub) -> None:
    p = sub.add_parser("gains", help="compute and check the MPC/ESO gains; write a gains file")
    add_scenario_option(p)
    p.add_argument("--controller", metavar="NAME", help="controller (default: the scenario's)")
    p.add_argument("--out", required=True, metavar="FILE", help="gains file to write (JSON)")
    p.add_argument("--header", metavar="FILE", help="also write the fixed-point constants as a C header")
    p.add_argument("--c-source", metavar="FILE", help="also write the fixed-point controller step as C "
                                                     "(generated from firmware/step_program.py)")
    p.set_defaults(run=run)


def format_stability(st: dict) -> str:
    labels = list(st["beta_ranges"])
    widths = {l: max(len("worst, " + l), 18) + 2 for l in labels}     # each column as wide as its title
    head = (f"{'joint':<6}{'rho at beta=1':>15}" + "".join(f"{'worst, ' + l:>{widths[l]}}" for l in labels)
            + f"{'rho eq. (22)':>14}")
    lines = [head]
    for j in ("hip", "knee"):
        r = st[j]
        lines.append(f"{j:<6}{r['rho_implemented']:>15.4f}" + "".join(
            f"{f'{r[ff]:.4f} (b={r[fb]:.2f})':>{widths[l]}}"
            for l in labels for ff, fb in ((f"rho_worst_{l}", f"beta_worst_{l}"),)) + f"{r['rho_eq22']:>14.4f}")
    for l, (lo, hi) in st["beta_ranges"].items():
        lines.append(f"beta range {l}: [{lo:.3f}, {hi:.3f}]")
    for j in ("hip", "knee"):
        iv = st[j]["stable_beta_interval"]
        lines.append(f"{j}: implemented loop stable for beta in " + (f"[{iv[0]:.3f}, {iv[1]:.3f}]" if iv else "(none)"))
    lines.append("rho: spectral radius of the implemented loop (plant, observer, MPC memory); "
                 "eq. (22) as the paper writes it")
    return "\n".join(lines)


def run(args) -> int:
    scenario = load_scenario(args.scenario)
    name = args.controller or scenario.controller.name
    if name not in CONTROLLERS or not CONTROLLERS[name].needs_gains:
        gained = [n for n, s in CONTROLLERS.items() if s.needs_gains]
        raise UserError(f"--controller {name}: expected a controller that runs on gains, one of {', '.join(gained)}")
    gains = compute_gains(name, scenario.params_for(name), scenario.run.ts_s,
                          beta_ranges=beta_ranges(scenario), timing=scenario.drives.timing)
    t = gains.timing
    print(f"{name}: Ts = {1000 * gains.ts_s:g} ms, Np = {gains.params.horizon_np}, Nc = {gains.params.horizon_nc}; "
          f"drives {t['rpdo_apply']} (input delay {1000 * t['plant_delay_s']:g} ms), designed for "
          f"{1000 * t['design_delay_s']:g} ms")
    print(format_stability(gains.stability))
    worst = max(gains.stability[j]["rho_implemented"] for j in ("hip", "knee"))
    if worst >= 1.0:
        raise UserError(f"refused: the implemented closed loop is unstable (rho = {worst:.4f} >= 1); "
                        f"no gains file written")
    program = controller_program(gains, scenario.leg, scenario.run.ts_s, scenario.actuators.limits_nm)
    try:
        rows = check(program)
    except FormatError as err:
        if args.header or args.c_source:
            raise UserError(f"refused for fixed point: {err}") from None
        rows = None
        print(f"fixed point: does not fit ({err}); the float firmware can run these gains, --arith fixed cannot")
    header = source = None
    if rows is not None:
        worst = max(worst_sums(program).values())
        lsb = max(abs(r["error"]) * 2 ** r["frac"] for r in rows)
        print(f"fixed point: {len(rows)} constants fit their Q formats (largest quantisation error {lsb:.2f} LSB), "
              f"largest int64 sum < 2^{math.log2(worst):.1f}")
        if args.header or args.c_source:
            header, source = c_header(gains, program), c_source(program)
    for option, path, text in (("--out", args.out, gains.to_json()), ("--header", args.header, header),
                               ("--c-source", args.c_source, source)):
        if path is None:
            continue
        try:
            Path(path).write_text(text)
        except OSError as err:
            raise UserError(f"{option} {path}: cannot write: {err.strerror}") from None
    for label in gains.stability["beta_ranges"]:
        if worst_rho(gains.stability, label) >= 1.0:
            print(f"warning: rho reaches {worst_rho(gains.stability, label):.4f} within the beta range {label}",
                  file=sys.stderr)
    print("wrote " + ", ".join(p for p in (args.out, args.header, args.c_source) if p))
    return 0
