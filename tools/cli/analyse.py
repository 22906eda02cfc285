"""``exohil analyse RUN``: a run directory's metrics.json, summary and verdict, from its files.

For any run directory: one ``exohil rehearse`` wrote (the same ``metrics.json`` it wrote, from
the same files and its ``run.json``), or one made by hand (``python -m exohil.bus.serve``, then
``exohil plant --out RUN``, ``exohil attach -f RUN/bus.log`` and the firmware, ours or a
foreign one), where the ending is unknown and the rest is measured as for a rehearsal.
"""
from __future__ import annotations

from pathlib import Path

from exohil.bus.recorder import find_log, log_path
from exohil.tools.rig.errors import UserError
from exohil.tools.cli.options import add_check_options, finish_checks, load_check_file
from exohil.tools.rig.run_directory import DESCRIPTIONS, copy_descriptions, write_outputs
from exohil.tools.rig.run_analysis import read_facts, run_document, run_scenario, summary_text

#: what makes a directory a run's: at least one of the processes' outputs or a bus log
RUN_FILES = ("plant_trace.npz", "plant.json", "firmware.json")


def add_subparser(sub) -> None:
    p = sub.add_parser("analyse", help="metrics.json, summary and verdict of a run directory (also one made by hand)")
    p.add_argument("run_dir", metavar="RUN", help="the run directory (exohil rehearse --out, or a run by hand)")
    p.add_argument("--scenario", metavar="FILE", help="the scenario the run ran (default: RUN/scenario.toml, "
                                                      "which rehearse and the plant write; else the packaged default)")
    p.add_argument("--no-write", action="store_true", help="print only: leave RUN's metrics.json and summary.txt")
    add_check_options(p)
    p.set_defaults(run=run)


def run(args) -> int:
    checks = load_check_file(args, "analyse")
    out = Path(args.run_dir)
    if not out.is_dir():
        raise UserError(f"{args.run_dir}: no such directory; expected a run directory (exohil rehearse --out)")
    if not any((out / name).exists() for name in RUN_FILES) and find_log(out) is None:
        raise UserError(f"{args.run_dir}: not a run directory; expected one of {', '.join(RUN_FILES)} or "
                        f"{log_path(out).name} (.blf, .asc) in it")
    facts = read_facts(out)
    scenario, note = run_scenario(out, facts, args.scenario)
    if note:
        print(f"note: {note}")
    result = run_document(scenario, out, facts)
    text = summary_text(result)
    print(text)
    if not args.no_write:
        error = write_outputs(out, result)
        if error:
            raise UserError(error)
        if not all((out / name).exists() for name in DESCRIPTIONS):
            try:
                copy_descriptions(out)          # a run by hand's directory: it decodes alone too
            except OSError as err:
                raise UserError(f"{out}: cannot copy the bus's descriptions: {err.strerror or err}") from None
        print(f"wrote {out}/metrics.json, {out}/summary.txt (the bus's descriptions exohil.dbc, drive.eds beside)")
    return finish_checks(args, "analyse", checks, result)
