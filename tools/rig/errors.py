"""The error a user's mistake raises: the CLI prints ``error: <message>`` and exits with 2."""
from __future__ import annotations

import sys


class UserError(Exception):
    """Bad input from the user (value, file, option); the message is one line."""


class RunError(Exception):
    """A run that started but failed (a child process died, the firmware went to its safe state):
    the CLI prints ``error: <message>`` and exits with 1."""


def run_script(main, argv=None) -> int:
    """``python -m exohil.tools.ROOM.X``: ``main(argv)``, with a user's mistake (a bad scenario or
    value) as one line and exit code 2, as on the ``exohil`` commands."""
    from exohil.scenario.loader import ScenarioError
    try:
        return main(argv)
    except (ScenarioError, UserError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
