"""``rehearse --firmware-cmd "CMD …"``: a firmware that is not ours in our firmware's place.

The rig runs its bus, logger, plant (the drives at their strictness) and analysis as for its own
firmware, and starts ``CMD`` instead of ``exohil.firmware.main``. What the command is told:

- **argv placeholders** (Python ``str.format`` fields in each word of the command, after
  ``shlex.split``): :data:`PLACEHOLDERS`; an unknown field or a stray brace is one line;
- **environment**: python-can's own configuration, ``CAN_INTERFACE``, ``CAN_CHANNEL`` and
  ``CAN_BITRATE`` (so a bare ``can.Bus()`` opens the rig's bus), and ``EXOHIL_BRIEF`` /
  ``EXOHIL_RUN_DIR``;
- **the brief** (``OUT/firmware_brief.json``): what a firmware configured for this scenario needs
  and the drives do not say (the period, the node ids, the heartbeat and consumer times, the
  RPDO's transmission type, the limits, the units to fall back on when a drive lacks 6076h or
  608Fh), the run's length, and where the scenario's reference table (``reference.csv``, the
  step's reference inputs per cycle, in rad) and its generated C step (compiled, cached) are.

The command's exit code is its ending: 0 completed, anything else failed (the drives must then
react as to a crash). It writes no ``firmware.json``; the metrics come from the plant's ground
truth and the bus log, as for ours.
"""
from __future__ import annotations

import csv
import json
import shlex
import shutil
import string
import sys
from pathlib import Path

from exohil.dbc.cia402 import CONTROLLER_NODE_ID, JOINTS, SYNC_COUNTER_OVERFLOW
from exohil.dbc.drive_objects import rpdo_transmission_type
from exohil.firmware.arith.native import cached_step
from exohil.firmware.registry import CONTROLLERS, scenario_controller
from exohil.tools.rig.closed_loop import control_steps
from exohil.tools.rig.errors import UserError

BRIEF = "firmware_brief.json"
REFERENCE = "reference.csv"

#: the fields a --firmware-cmd may use, and what each becomes
PLACEHOLDERS = {
    "python": "the Python interpreter that runs exohil",
    "interface": "the bus's python-can interface (exohil for the embedded bus, socketcan, ...)",
    "channel": "the bus's python-can channel (the embedded hub's socket, vcan0, ...)",
    "bitrate": "the bus's bit rate (bit/s)",
    "out": "the run directory",
    "brief": f"OUT/{BRIEF}: the scenario's facts for a firmware (docs/bus.md, 'A foreign firmware in rehearse')",
    "eds": "OUT/drive.eds, the drives' electronic data sheet",
    "dbc": "OUT/exohil.dbc, the bus's message set",
    "reference": f"OUT/{REFERENCE}: the law's reference inputs per cycle (rad)",
    "c_library": "the scenario's generated C step, compiled for this host (a shared library)",
    "ts_s": "the SYNC period (s)",
    "cycles": "the control periods to run",
}


def check_template(template: str) -> list[str]:
    """The command's words; a command that does not split, is empty, or names an unknown field
    is one line."""
    try:
        words = shlex.split(template)
    except ValueError as err:
        raise UserError(f"--firmware-cmd {template!r}: {err}; expected a shell-quoted command") from None
    if not words:
        raise UserError("--firmware-cmd: expected a command, got an empty string")
    for word in words:
        try:
            fields = [f for _, f, _, _ in string.Formatter().parse(word) if f is not None]
        except ValueError as err:
            raise UserError(f"--firmware-cmd: {word!r}: {err} (a literal brace is written {{{{ or }}}})") from None
        for name in fields:
            if name not in PLACEHOLDERS:
                raise UserError(f"--firmware-cmd: unknown placeholder {{{name}}}; expected one of "
                                + ", ".join(f"{{{p}}}" for p in PLACEHOLDERS))
    check_program(words)
    return words


def check_program(words: list[str]) -> None:
    """The command's program exists (``{python}`` is this interpreter): one line before anything
    starts, not an error from the process start once the bus and the plant are up."""
    program = words[0].replace("{python}", sys.executable)
    if "{" in program:
        return                              # named by another placeholder: known only at the start
    if shutil.which(program) is None:
        raise UserError(f"--firmware-cmd: {program}: no such program (not on PATH, or not executable); expected "
                        "a command such as \"{python} examples/foreign_firmware.py --brief {brief}\"")


def command_line(template: str, values: dict) -> list[str]:
    """The command with its placeholders filled in."""
    return [word.format_map(values) for word in check_template(template)]


def bus_of(embedded, config) -> tuple[str, str, int | None]:
    """(interface, channel, bitrate) a client of the rig's bus opens."""
    if embedded is not None:
        return embedded.client_interface, embedded.client_channel, config.bitrate
    return config.interface, str(config.channel or ""), config.bitrate


def brief(scenario, gains, out: Path, realtime: bool) -> dict:
    """The brief's document (``gains``: None for a law without; then there is neither a
    reference table of its inputs nor a C step). ``table`` holds the reference table's header
    and rows until :func:`prepare` writes them (it is not part of the file)."""
    name = scenario.controller.name
    d, sup, sensors = scenario.drives, scenario.supervisor, scenario.sensors
    doc = {"controller": name, "ts_s": scenario.run.ts_s, "cycles": control_steps(scenario), "realtime": realtime,
           "nodes": {"controller": CONTROLLER_NODE_ID, **{j.lower(): n for j, n in JOINTS.items()}},
           "controller_heartbeat_period_s": sup.heartbeat_period_s,
           "drive_heartbeat_period_s": d.heartbeat_period_s, "consumer_timeout_s": d.controller_timeout_s,
           "rpdo_transmission_type": rpdo_transmission_type(d.rpdo_apply),
           "abort_connection_option": d.abort_connection_option,
           "torque_limits_nm": dict(zip(("hip", "knee"), scenario.actuators.limits_nm)),
           "rated_torque_nm": dict(zip(("hip", "knee"), d.rated_nm)),
           "encoder_counts_per_rev": sensors.encoder_counts_per_rev,
           "sync_counter_overflow": SYNC_COUNTER_OVERFLOW,
           "reference": None, "c_library": None, "c_source": None, "table": None}
    if gains is not None and CONTROLLERS[name].needs_gains:
        law = scenario_controller(scenario, gains, "float")
        names = [n for n, _ in law.program.inputs][len(law.program.inputs) - len(law.rows[0]):]
        step = cached_step(law.program).build                 # the same program, compiled for this host
        doc.update(reference=str(out / REFERENCE), c_library=step.library,
                   c_source=str(Path(step.library).with_name(f"{law.program.name}_step.c")),
                   table=(["k", *names], [[k, *(repr(float(v)) for v in row)] for k, row in enumerate(law.rows)]))
    return doc


def prepare(template: str, brief_doc: dict, out: Path, bus: tuple) -> tuple[list[str], dict]:
    """(argv, environment additions) of the foreign firmware; writes the brief (``brief_doc``,
    made by :func:`brief` before the bus opened) with the bus it runs on."""
    interface, channel, bitrate = bus
    doc = {**brief_doc, "bus": {"interface": interface, "channel": channel, "bitrate": bitrate}}
    table = doc.pop("table")
    if table is not None:
        with open(out / REFERENCE, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(table[0])
            w.writerows(table[1])
    (out / BRIEF).write_text(json.dumps(doc, indent=2) + "\n")
    values = {"python": sys.executable, "interface": interface, "channel": channel, "bitrate": bitrate or "",
              "out": str(out), "brief": str(out / BRIEF), "eds": str(out / "drive.eds"), "dbc": str(out / "exohil.dbc"),
              "reference": doc["reference"] or "", "c_library": doc["c_library"] or "", "ts_s": repr(doc["ts_s"]),
              "cycles": str(doc["cycles"])}
    env = {"CAN_INTERFACE": interface, "CAN_CHANNEL": channel, "EXOHIL_BRIEF": str(out / BRIEF),
           "EXOHIL_RUN_DIR": str(out)}
    if bitrate:
        env["CAN_BITRATE"] = str(bitrate)
    return command_line(template, values), env


def plan(template: str, scenario, gains, out: Path, realtime: bool) -> dict:
    """Before the bus opens: the command checked, the reference table and the C step made (a
    compiler that refuses is one line now, not a plant left waiting), the brief's document."""
    check_template(template)
    doc = brief(scenario, gains, out, realtime)
    for needed in ("reference", "c_library"):
        if not doc[needed] and any(f"{{{needed}}}" in w for w in shlex.split(template)):
            raise UserError(f"--firmware-cmd: {{{needed}}}: controller {scenario.controller.name!r} has no "
                            f"generated step; expected an observer + MPC controller")
    return doc
