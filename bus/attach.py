"""``exohil attach [can.logger options]`` (``tools/cli/attach.py``): python-can's logger on a run's bus, from this
installation (where the ``exohil`` interface is registered, whatever the shell's ``python``).

Every option is ``can.logger``'s own (``-f FILE`` to write a log, ``--filter``, ...). Without
``-i`` and a python-can configuration it attaches to the embedded bus: the hub given by ``-c``,
else the one exohil hub running on this machine (a rehearsal's, or ``python -m exohil.bus.serve``'s,
the persistent bus), found among the abstract Unix sockets of ``/proc/net/unix``. It ends when
the hub closes (the end of a rehearsal), its log flushed, or on Ctrl-C.
"""
from __future__ import annotations

import sys
from pathlib import Path

from exohil.bus.unix_bus import ADDRESS_PREFIX

ACCEPTING = 0x00010000          # __SO_ACCEPTCON in /proc/net/unix's Flags: a listening socket


def running_hubs(proc_net_unix: str = "/proc/net/unix") -> list[str]:
    """The channels of the exohil hubs listening on this machine (its network namespace)."""
    prefix = "@" + ADDRESS_PREFIX[1:]
    try:
        lines = open(proc_net_unix).read().splitlines()[1:]
    except OSError:
        return []
    hubs = []
    for line in lines:
        fields = line.split()
        if len(fields) >= 8 and fields[-1].startswith(prefix) and int(fields[3], 16) & ACCEPTING:
            hubs.append(fields[-1][len(prefix):])
    return sorted(set(hubs))


def logger_argv(args: list[str], hubs: list[str], configured: bool) -> list[str]:
    """``can.logger``'s arguments: ``args``, with ``-i exohil -c HUB`` when no bus is given
    (``configured``: python-can's configuration names one). Raises ``ValueError`` (one line)
    when the embedded bus is meant but no single hub is running."""
    given = {a.split("=")[0] for a in args}
    if given & {"-i", "--interface", "-h", "--help"} or configured:
        return args
    if given & {"-c", "--channel"}:
        return ["-i", "exohil", *args]
    if not hubs:
        raise ValueError("no exohil bus is running on this machine: expected a rehearsal running, or "
                         "`python -m exohil.bus.serve` (the persistent bus), or -i/-c of another bus")
    if len(hubs) > 1:
        raise ValueError(f"{len(hubs)} exohil buses are running ({', '.join(hubs)}): expected -c CHANNEL of one")
    return ["-i", "exohil", "-c", hubs[0], *args]


def main(argv: list[str]) -> int:
    import can.logger
    from exohil.bus.connect import BusConfigError, resolve
    try:
        configured = not resolve(None, None, None).is_embedded     # python-can's configuration names a bus
    except BusConfigError:                      # a broken configuration: can.logger says so
        configured = True
    try:
        args = logger_argv(list(argv), running_hubs(), configured)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    log_file = _log_file(args)
    if log_file:                                # a run directory made by hand: made here
        try:
            Path(log_file).parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            print(f"error: -f {log_file}: cannot create its directory: {err.strerror}", file=sys.stderr)
            return 2
    sys.argv = ["exohil attach", *args]
    try:
        can.logger.main()
    except KeyboardInterrupt:
        pass
    except OSError as err:                      # the log cannot be written, the bus cannot be opened
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{err.strerror or err}", file=sys.stderr)
        return 1
    return 0


def _log_file(args: list[str]) -> str | None:
    """The ``-f/--file_name`` of can.logger's arguments, if any."""
    for i, arg in enumerate(args):
        if arg in ("-f", "--file_name") and i + 1 < len(args):
            return args[i + 1]
        if arg.startswith("--file_name="):
            return arg.split("=", 1)[1]
    return None
