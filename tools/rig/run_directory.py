"""A rehearsal's run directory (``--out``): made and probed before the run, one rehearsal at a
time in it, the bus's descriptions beside its log, and the small files that say how the run
ended written into room taken at the start (a run that fills the disk still ends with them)."""
from __future__ import annotations

import contextlib
import os
from importlib import resources
from pathlib import Path

from exohil.bus.node_process import make_out_dir
from exohil.model import strict_json
from exohil.record.reserved_file import write_reserved
from exohil.tools.rig.errors import UserError
from exohil.tools.rig.run_analysis import FACTS_FILE, summary_text

#: the bus's descriptions, copied beside every run's bus log: the run directory decodes alone
DESCRIPTIONS = ("exohil.dbc", "drive.eds")
#: the files whose room is taken before the run
RESERVED = ("metrics.json", "summary.txt", FACTS_FILE)


def copy_descriptions(out: Path) -> None:
    """``exohil.dbc`` (cantools, CANoe, SavvyCAN) and ``drive.eds`` (the drives' object
    dictionary, canopen) into ``out``, as the packaged ones."""
    for name in DESCRIPTIONS:
        (out / name).write_bytes(resources.files("exohil.dbc").joinpath(name).read_bytes())


def writable_directory(out: Path, reserved: tuple[str, ...] = ()) -> None:
    """Make ``out`` (and its parents), check that files can be made in it and take the room of
    the ``reserved`` files (``bus.node_process.make_out_dir``): one line if not."""
    error = make_out_dir(str(out), reserved)
    if error:
        raise UserError(error)


@contextlib.contextmanager
def run_directory_lock(out: Path):
    """One rehearsal per run directory: a second one on the same ``--out`` is refused in one
    line (``fcntl.flock`` on ``out/.lock``, released by the OS if this process dies)."""
    import fcntl
    lock = open(out / ".lock", "a+")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.seek(0)
        holder = lock.read().strip() or "another process"
        lock.close()
        raise UserError(f"--out {out}: in use by another rehearsal (pid {holder}); expected a directory of its own")
    try:
        lock.seek(0)
        lock.truncate()
        lock.write(str(os.getpid()))
        lock.flush()
        yield
    finally:
        lock.close()


def write_outputs(out: Path, result: dict, facts: dict | None = None) -> str | None:
    """metrics.json, summary.txt and, with ``facts``, run.json (into the room reserved for them at
    the start); the line that says what could not be written, or None."""
    files = [("metrics.json", lambda: strict_json.dumps(result)), ("summary.txt", lambda: summary_text(result) + "\n")]
    if facts is not None:
        files.append((FACTS_FILE, lambda: strict_json.dumps(facts)))
    for name, text in files:
        try:
            write_reserved(out / name, text())
        except OSError as err:
            return f"cannot write {out / name}: {err.strerror or err} (the run's other outputs are in {out})"
    return None
