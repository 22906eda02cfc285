"""The error a user's mistake raises: the CLI prints ``error: <message>`` and exits with 2."""


class UserError(Exception):
    """Bad input from the user (value, file, option); the message is one line."""


class RunError(Exception):
    """A run that started but failed (a child process died, the firmware went to its safe state):
    the CLI prints ``error: <message>`` and exits with 1."""
