"""Writes ``docs/fixed-point.md`` from ``firmware/qformats.py`` (``python -m tools.qformat_docs``)."""
from __future__ import annotations

import sys
from pathlib import Path

from firmware.qformats import ACCUMULATOR_FRAC, CONSTANTS, SIGNALS

INTRO = """# Fixed point

The Q formats of the firmware's ESO + MPC, one table in `firmware/qformats.py` (this file is
generated from it by `python -m tools.qformat_docs`; a test checks it is current). Signed 32-bit
words; Q*f* has *f* fraction bits. Rounding of constants: to nearest, ties away from zero.

`exohil gains --header FILE` quantises every gain into its format, refuses a design with a
constant that does not fit (one line naming it), checks the worst case of the MPC sum against
int64, and writes a C header: each gain as an `int32_t` with its real value, Q format and
quantisation error, the parameters, and a hash of the configuration.

Status (issue 6): the table, the quantisation and its checks, and the header are in place; the
bit-accurate integer model of the control law, the generated C step checked bit-exact, and
`--arith fixed` are not yet.
"""


def _table(formats) -> list[str]:
    rows = ["| name | unit | format | LSB | range | why |", "|---|---|---|---|---|---|"]
    for f in formats.values():
        rows.append(f"| `{f.name}` | {f.unit} | Q{f.frac} | {f.lsb:.3g} | [{f.min_value:g}, {f.max_value:.6g}] | {f.why} |")
    return rows


def render() -> str:
    return "\n".join([INTRO, "## Signals", "", *_table(SIGNALS), "", "## Constants", "", *_table(CONSTANTS), "",
                      "## The MPC sum", "",
                      f"Each product k·x is exact in int64 (two int32 multiply to < 2^62), rounded to Q{ACCUMULATOR_FRAC} "
                      "(the acceleration format plus 8 guard bits) and summed in int64; `design/fixed_gains.py` "
                      "bounds the sum with every operand at the edge of its format.", ""])


def main() -> int:
    path = Path(__file__).resolve().parents[1] / "docs" / "fixed-point.md"
    path.write_text(render())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
