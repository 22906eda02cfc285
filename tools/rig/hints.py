"""Commands in hints as a user can run them from a plain shell: the ``exohil`` of this
installation (its path when the shell would not find it, as with a venv not activated)."""
from __future__ import annotations

import shlex
import shutil
import sys
from pathlib import Path


def tool_command(name: str, module: str | None = None) -> str:
    """A console script of this installation (``exohil``, ``cantools``): its bare name when the
    shell's PATH finds this one, else its path (``.venv/bin/exohil``, relative to the working
    directory when inside it), else ``python -m MODULE``."""
    here = Path(sys.executable).parent / name
    found = shutil.which(name)
    if found and here.exists() and Path(found).resolve() == here.resolve():
        return name
    if here.exists():
        try:
            return shlex.quote(str(here.relative_to(Path.cwd())))
        except ValueError:
            return shlex.quote(str(here))
    return f"{shlex.quote(sys.executable)} -m {module or name}"


def command(*args, tool: str = "exohil") -> str:
    """``exohil ARGS…`` (or another ``tool``'s) as :func:`tool_command` spells it, each argument
    quoted for the shell."""
    return " ".join([tool_command(tool), *(shlex.quote(str(a)) for a in args)])
