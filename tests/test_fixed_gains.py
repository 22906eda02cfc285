"""Fixed-point constants: formats, quantisation, refusals, accumulator bound, the C header."""
import dataclasses
import shutil
import subprocess
from pathlib import Path

import pytest

from exohil.design.fixed_gains import c_header, check, quantise
from exohil.design.gains_builder import compute_gains
from exohil.firmware.qformats import CONSTANTS, FormatError, QFormat
from exohil.firmware.registry import CONTROLLERS
from exohil.firmware.step_program import controller_program
from exohil.model.leg_params import LegParams
from exohil.tools.cli.main import main

MPC = [n for n, s in CONTROLLERS.items() if s.needs_gains]


def program_of(g):
    return controller_program(g, LegParams(), 0.01, (50.0, 25.0))


def test_formats_round_to_nearest_and_refuse_out_of_range():
    q = QFormat("x", "rad", 28, "test")
    assert q.to_int(1.0) == 2 ** 28 and q.to_int(-0.5 * q.lsb) == -1 and q.to_int(0.49 * q.lsb) == 0
    assert q.max_value == pytest.approx(8.0 - q.lsb)
    with pytest.raises(FormatError, match=r"x = 8 rad: does not fit Q28 \(range \[-8, 8\]\)"):
        q.to_int(8.0)


@pytest.mark.parametrize("name", MPC)
def test_default_designs_fit_their_formats_within_half_an_lsb(name):
    g = compute_gains(name, CONTROLLERS[name].default_params(0.01, "ideal"), 0.01, with_stability=False)
    rows = check(program_of(g))
    names = {r["name"] for r in rows}
    assert {f"{j}_{c}" for j in ("hip", "knee") for c in ("l1", "l2", "l3", "k_x1", "k_y", "phi_01")} <= names
    for r in rows:
        assert abs(r["error"]) <= 0.5 * 2.0 ** -r["frac"] + 1e-15, r


def test_a_design_outside_the_formats_is_refused_naming_the_constant():
    # the paper's Euler ESO at ω_o = 125 rad/s: l1 = 3.75 and l2 = 469 fit, l3 = ω_o³·Ts = 19 531 does not
    p = dataclasses.replace(CONTROLLERS["eso_mpc_paper"].default_params(0.01, "ideal"), omega_o_rad_s=125.0)
    g = compute_gains("eso_mpc_paper", p, 0.01, with_stability=False)
    with pytest.raises(FormatError, match=r"^hip_l3: l3 = .* does not fit Q17"):
        quantise(program_of(g))


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
def test_the_header_compiles_and_holds_every_constant(tmp_path):
    params = CONTROLLERS["eso_mpc"].default_params(0.01, "ideal")
    g = compute_gains("eso_mpc", params, 0.01, with_stability=False)
    header = tmp_path / "gains.h"
    header.write_text(c_header(g, program_of(g)))
    source = tmp_path / "use.c"
    source.write_text('#include "gains.h"\nint main(void) { return (int)(hip_k_x1 > 0 && knee_l3 > 0 ? 0 : 1); }\n')
    exe = tmp_path / "use"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", str(source), "-o", str(exe)], check=True,
                   cwd=tmp_path, timeout=60)
    assert subprocess.run([str(exe)], timeout=10).returncode == 0
    text = header.read_text()
    for r in check(program_of(g)):
        assert f"static const int32_t {r['name']} = {r['raw']};" in text
    assert "EXOHIL_GAINS_CONFIG_HASH" in text and f"omega_o_rad_s = {params.omega_o_rad_s}" in text


def test_gains_header_refusal_is_one_line(tmp_path, capsys, monkeypatch):
    # a stable design whose l3 (31 1/s²) does not fit a format of range ±2
    from exohil.firmware import qformats
    monkeypatch.setitem(qformats.CONSTANTS, "l3", QFormat("l3", "1/s^2", 30, "too narrow, for the test"))
    rc = main(["gains", "--controller", "eso_mpc", "--out", str(tmp_path / "g.json"),
               "--header", str(tmp_path / "g.h")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: refused for fixed point: hip_l3") and err.count("\n") == 1
    assert not (tmp_path / "g.h").exists()


def test_fixed_point_docs_are_generated_from_the_table():
    from exohil.tools.gen.qformat_docs import render
    assert (Path(__file__).resolve().parents[1] / "docs" / "fixed-point.md").read_text() == render()
    assert set(CONSTANTS) >= {"l1", "l2", "l3", "k_ref"}


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
def test_gains_writes_the_c_step_that_compiles(tmp_path, capsys):
    out = tmp_path / "step.c"
    assert main(["gains", "--controller", "eso_mpc", "--out", str(tmp_path / "g.json"), "--c-source", str(out)]) == 0
    assert "fixed point: " in capsys.readouterr().out
    text = out.read_text()
    assert "void exohil_step(int32_t *state, uint32_t *counters, const int32_t *in, int32_t *out)" in text
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-c", str(out), "-o",
                    str(tmp_path / "step.o")], check=True, timeout=60)
